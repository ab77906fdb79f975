#!/usr/bin/env bash
# The label-input choice, made where the evaluation never looks (docs/runtime.md, "The label
# input"): a model trained on two of the three training labels is run at the third, which it
# never saw — an extrapolated label that is a *training* label of the full data — with the
# label input as commanded and clamped to the labels it was trained on. Trial seed 1000,
# 15 and 10 cm, 5 trials per cell: never the evaluation's labels (0.2/1.0/1.4 Hz) or seed (0).
# usage: DATA=DIR OUT=DIR scripts/label_edge.sh METHOD [SEED]     (from the repository root)
# DATA: the 18 demonstrations (e.g. runs/beat3/out/demos). Writes OUT/demos_{lo,hi},
# OUT/METHOD_{lo,hi}[_sSEED] (the runs) and OUT/probe/METHOD_{lo,hi}_{commanded,clamped}.
set -euo pipefail
data=${DATA:?set DATA to the dataset of the 18 demonstrations}
out=${OUT:-runs/edge}
method=$1; seed=${2:-0}
py=.venv/bin/python; vfil=.venv/bin/vfil
suffix=$([ "$seed" = 0 ] && echo "" || echo "_s$seed")
mkdir -p "$out/probe"
[ -f "$out/demos_lo/dataset.json" ] || $py scripts/dataset_subset.py "$data" "$out/demos_lo" 0.4,0.6
[ -f "$out/demos_hi/dataset.json" ] || $py scripts/dataset_subset.py "$data" "$out/demos_hi" 0.6,0.8
for side in lo hi; do
    run="$out/${method}_${side}${suffix}"
    [ -f "$run/best/checkpoint.json" ] || $vfil train --data "$out/demos_$side" --method "$method" \
        --seed "$seed" --quiet --out "$run" > "$run.train.log" 2>&1 &
done
wait
for side in lo hi; do
    label=$([ $side = lo ] && echo 0.8 || echo 0.4)
    for mode in commanded clamped; do
        $vfil evaluate "--$method" "$out/${method}_${side}${suffix}" --methods "$method" \
            --data "$data" --labels "$label" --heights-cm 15,10 --trials 5 --seed 1000 \
            --label-input "$mode" --lag-cache "$out/tracking_lag.json" \
            --out "$out/probe/${method}_${side}${suffix}_$mode" > "$out/probe/${method}_${side}${suffix}_$mode.log" 2>&1
    done
done
echo "done: $out/probe/${method}_*${suffix}_*/table.md"
