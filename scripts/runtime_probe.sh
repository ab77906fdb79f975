#!/usr/bin/env bash
# One runtime variant (options of `vfil evaluate`) against another, paired: the same
# checkpoints, demonstrations and trial seeds, only the options changed. Chosen where the
# evaluation never looks (trial seed 1000, never the protocol's 0; docs/runtime.md):
#   train  — the run's models at the training labels 0.4/0.6/0.8 Hz, 15 and 10 cm, 3 trials;
#   edge   — VFIL trained on two training labels, run at the third, which it never saw
#            (EDGE/vfil_lo: 0.4 + 0.6 Hz, at 0.8 Hz; EDGE/vfil_hi: 0.6 + 0.8 Hz, at 0.4 Hz;
#            trained as scripts/label_edge.sh does, on EDGE/demos_lo and EDGE/demos_hi, which
#            are then their --data: what a bound read from the data sees is the model's own
#            training data), 15 and 10 cm, EDGE_TRIALS trials (default 5). CFIL's edges too
#            where EDGE/cfil_lo and EDGE/cfil_hi exist (scripts/label_edge.sh cfil).
# PLAN=protocol instead runs the paper's protocol (0.2/0.6/1.0/1.4 Hz, 5 trials, seed 0) on the
# run's models: an ablation after the choice, never a basis for it.
# usage: RUN=DIR [EDGE=DIR] OUT=DIR [PLAN=probe|protocol] [METHODS="vfil cfil"] \
#            scripts/runtime_probe.sh NAME [EVALUATE OPTIONS...]
#   e.g. NAME g0 (no options: the defaults) and NAME g0.5 --tempo-servo 0.5. Writes
#   OUT/{train,lo,hi}_NAME[_cfil] (or OUT/protocol_NAME[_cfil]); then
#   python scripts/paired_table.py OUT/train_g0 OUT/train_g0.5 (and the same for lo, hi).
set -euo pipefail
run=${RUN:?set RUN to a reproduce output directory}
edge=${EDGE:-}
out=${OUT:-runs/tempo}
plan=${PLAN:-probe}
name=${1:?name the variant}; shift
vfil=.venv/bin/vfil
mkdir -p "$out"
if [ ! -f "$out/tracking_lag.json" ] && [ -f "$run/eval/tracking_lag.json" ]; then
    cp "$run/eval/tracking_lag.json" "$out/tracking_lag.json"  # the run's measured leads
fi
evaluate() {  # DEST METHOD CHECKPOINT DATA ARGS...
    local dest=$1 method=$2 model=$3 data=$4; shift 4
    [ -f "$dest/table.md" ] || $vfil evaluate "--$method" "$model" --methods "$method" \
        --data "$data" --heights-cm 15,10 --lag-cache "$out/tracking_lag.json" --quiet \
        --out "$dest" "$@" > "$dest.log" 2>&1
}
for method in ${METHODS:-vfil}; do
    ckpt="$run/runs/$method"; [ -d "$ckpt/seed_0" ] && ckpt="$ckpt/seed_0"
    tag=$([ "$method" = vfil ] && echo "$name" || echo "${name}_$method")
    if [ "$plan" = protocol ]; then
        evaluate "$out/protocol_$tag" "$method" "$ckpt" "$run/demos" --labels 0.2,0.6,1.0,1.4 --trials 5 \
            --seed 0 "$@"
        continue
    fi
    evaluate "$out/train_$tag" "$method" "$ckpt" "$run/demos" --labels 0.4,0.6,0.8 --trials 3 --seed 1000 "$@"
    if [ -n "$edge" ] && [ -d "$edge/${method}_lo" ]; then
        evaluate "$out/lo_$tag" "$method" "$edge/${method}_lo" "$edge/demos_lo" --labels 0.8 \
            --trials "${EDGE_TRIALS:-5}" --seed 1000 "$@"
        evaluate "$out/hi_$tag" "$method" "$edge/${method}_hi" "$edge/demos_hi" --labels 0.4 \
            --trials "${EDGE_TRIALS:-5}" --seed 1000 "$@"
    fi
done
echo "done: $out"
