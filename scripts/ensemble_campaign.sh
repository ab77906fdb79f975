#!/usr/bin/env bash
# Ensembles of K training seeds (docs/training.md, "Ensembles of training seeds"): each
# ensemble is one policy that averages its members' outputs each model step (`vfil ensemble`).
# Ensemble i of method M has the members of training seeds K*i .. K*i+K-1, trained with the
# method's recipe on the campaign's demonstrations: seeds 0..2 are the campaign's own runs, the
# others are trained here (`vfil train`, two at a time, one per core).
# Each ensemble is probed as docs/training.md chooses recipes (training labels 0.4/0.6/0.8 Hz,
# 15 and 10 cm, 3 trials per cell, trial seed 1000), beside the same probe of the single run of
# training seed I, and run by the paper's protocol on the campaign's trial seeds and leads.
# usage: CAMPAIGN=runs/beat3/out OUT=runs/ensemble scripts/ensemble_campaign.sh [METHOD...]
#   ENSEMBLES (default 3) and K (default 3). Another recipe than the campaign's: SUFFIX names
#   its runs (M_sS$SUFFIX), TRAIN_ARGS are its `vfil train` options, and PRETRAINED is a
#   directory that already holds some of them (e.g. SUFFIX=_passes4 TRAIN_ARGS="--feedback-passes
#   4" PRETRAINED=runs/recipes/runs). Writes OUT/runs/M_sS, OUT/ens/M_eI,
#   OUT/probe/M/seed_I, OUT/eval/M/seed_I. Then, paired with the single runs of seeds 0..:
#   python scripts/paired_table.py CAMPAIGN/eval OUT/eval/M OUT/eval/M/table.md
#   python scripts/paired_table.py OUT/probe_single/M OUT/probe/M
set -euo pipefail
campaign=${CAMPAIGN:-runs/beat3/out}
out=${OUT:-runs/ensemble}
ensembles=${ENSEMBLES:-3}
k=${K:-3}
suffix=${SUFFIX:-}
pretrained=${PRETRAINED:-}
read -r -a train_args <<< "${TRAIN_ARGS:-}"
vfil=.venv/bin/vfil
data="$campaign/demos"
read -r -a methods <<< "${*:-vfil cfil}"
mkdir -p "$out/runs" "$out/ens" "$out/logs"
member() {  # METHOD SEED: the run directory of that training seed
    if [ -z "$suffix" ] && [ -d "$campaign/runs/$1/seed_$2" ]; then
        echo "$campaign/runs/$1/seed_$2"
    elif [ -n "$pretrained" ] && [ -d "$pretrained/$1_s$2$suffix" ]; then
        echo "$pretrained/$1_s$2$suffix"
    else echo "$out/runs/$1_s$2$suffix"; fi
}
train() {  # METHOD SEED
    local run; run=$(member "$1" "$2")
    [ -f "$run/best/checkpoint.json" ] || $vfil train --data "$data" --method "$1" --seed "$2" \
        "${train_args[@]}" --quiet --out "$run" > "$out/logs/train_$1_s$2$suffix.log" 2>&1
}
evaluate() {  # METHOD SOURCE DEST LABELS SEED LAG
    [ -f "$3/table.md" ] || $vfil evaluate "--$1" "$2" --methods "$1" --data "$data" \
        --labels "$4" --heights-cm 15,10 --trials "$5" --seed "$6" --lag-cache "$7" \
        --quiet --out "$3" > "$3.log" 2>&1
}
for method in "${methods[@]}"; do
    seeds=()
    for ((s = 0; s < ensembles * k; s++)); do seeds+=("$s"); done
    for ((i = 0; i < ${#seeds[@]}; i += 2)); do
        for s in "${seeds[@]:i:2}"; do train "$method" "$s" & done
        wait
    done
    for ((e = 0; e < ensembles; e++)); do
        members=()
        for ((j = 0; j < k; j++)); do members+=("$(member "$method" $((k * e + j)))"); done
        ens="$out/ens/${method}_e$e"
        [ -f "$ens/ensemble.json" ] || $vfil ensemble "${members[@]}" --out "$ens"
        mkdir -p "$out/probe/$method" "$out/eval/$method" "$out/probe_single/$method"
        evaluate "$method" "$(member "$method" "$e")" "$out/probe_single/$method/seed_$e" \
            0.4,0.6,0.8 3 1000 "$out/tracking_lag.json"
        evaluate "$method" "$ens" "$out/probe/$method/seed_$e" 0.4,0.6,0.8 3 1000 \
            "$out/tracking_lag.json"
        evaluate "$method" "$ens" "$out/eval/$method/seed_$e" 0.2,0.6,1.0,1.4 5 0 \
            "$campaign/eval/tracking_lag.json"
    done
done
