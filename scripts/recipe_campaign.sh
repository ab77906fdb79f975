#!/usr/bin/env bash
# A candidate training recipe for both methods alike, three training seeds each, chosen by the
# procedure of docs/training.md: a closed-loop probe at the TRAINING labels 0.4/0.6/0.8 Hz, 15 and
# 10 cm, 3 trials per cell, trial seed 1000 (never the evaluation's labels or seed), paired with
# the same probe of the campaign's own runs (the chosen recipes; probed once, as M_sS_campaign).
# usage: CAMPAIGN=runs/beat3/out OUT=runs/recipes scripts/recipe_campaign.sh NAME [vfil train options...]
#   e.g. scripts/recipe_campaign.sh all18 --val-demos 0
#        scripts/recipe_campaign.sh passes4 --feedback-passes 4
# METHODS (default "vfil cfil") and SEEDS (default "0 1 2") narrow it. Writes OUT/runs/M_sS_NAME,
# OUT/probe/M_sS_{campaign,NAME}, OUT/logs/. Compare with
# `python scripts/paired_table.py OUT/probe/M_sS_campaign OUT/probe/M_sS_NAME`.
set -euo pipefail
campaign=${CAMPAIGN:-runs/beat3/out}
out=${OUT:-runs/recipes}
name=$1; shift
data="$campaign/demos"
vfil=.venv/bin/vfil
mkdir -p "$out/runs" "$out/probe" "$out/logs"
probe() {  # METHOD RUN PROBE_NAME
    local dest="$out/probe/$3"
    [ -f "$dest/table.md" ] || $vfil evaluate "--$1" "$2" --methods "$1" --data "$data" \
        --labels 0.4,0.6,0.8 --heights-cm 15,10 --trials 3 --seed 1000 --workers 1 \
        --lag-cache "$out/tracking_lag.json" --out "$dest" > "$dest.log" 2>&1
}
candidate() {  # METHOD SEED TRAIN_OPTIONS...
    local method=$1 seed=$2 run="$out/runs/$1_s$2_$name"; shift 2
    [ -f "$run/best/checkpoint.json" ] || $vfil train --data "$data" --method "$method" \
        --seed "$seed" --quiet --out "$run" "$@" > "$out/logs/train_${method}_s${seed}_$name.log" 2>&1
    probe "$method" "$run" "${method}_s${seed}_$name"
    probe "$method" "$campaign/runs/$method/seed_$seed" "${method}_s${seed}_campaign"
}
read -r -a methods <<< "${METHODS:-vfil cfil}"
read -r -a seeds <<< "${SEEDS:-0 1 2}"
# The lead cache first, once, so that parallel probes do not measure it twice.
probe "${methods[0]}" "$campaign/runs/${methods[0]}/seed_${seeds[0]}" "${methods[0]}_s${seeds[0]}_campaign"
jobs=()
for seed in "${seeds[@]}"; do for method in "${methods[@]}"; do jobs+=("$method $seed"); done; done
for ((i = 0; i < ${#jobs[@]}; i += 2)); do  # two at a time, one per core
    for job in "${jobs[@]:i:2}"; do (candidate $job "$@") & done
    wait
done
echo "done: $out/probe/*_$name/table.md"
