#!/usr/bin/env bash
# Closed-loop checkpoint selection, chosen where the evaluation never looks: the held-out-edge
# runs of scripts/label_edge.sh (each trained on two of the three training labels) are probed by
# `vfil select` at their own two labels (its defaults: both heights, 2 trials per cell, probe
# seed 1 000 003, avoiding the edge probe's trial seed 1000), then RUN/selected is run at the
# third label exactly as scripts/average_probe.sh ran RUN/best: trial seed 1000, 15 and 10 cm,
# 5 per cell, the same lag cache. Compare with
# `python scripts/paired_table.py OUT/average/NAME_best OUT/selection/NAME_selected`.
# usage: OUT=runs/edge scripts/selection_edge.sh RUN_NAME...   (e.g. vfil_lo vfil_hi_s1 cfil_lo)
# Needs OUT/average/NAME_best from scripts/average_probe.sh for the pairing. Two runs at a time.
set -euo pipefail
out=${OUT:-runs/edge}
data=${DATA:-runs/beat3/out/demos}
vfil=.venv/bin/vfil
mkdir -p "$out/selection"
select_run() {
    local name=$1 run="$out/$1" side
    case $name in *_lo*) side=lo ;; *) side=hi ;; esac
    [ -f "$run/selected/checkpoint.json" ] || $vfil select "$run" --data "$out/demos_$side" \
        --eval-seed 1000 --workers 1 --quiet > "$out/selection/select_$name.log" 2>&1
}
evaluate_run() {
    local name=$1 run="$out/$1" method=${1%%_*} label
    case $name in *_lo*) label=0.8 ;; *) label=0.4 ;; esac
    local dest="$out/selection/${name}_selected"
    [ -f "$dest/table.md" ] || $vfil evaluate "--$method" "$run/selected" --methods "$method" \
        --data "$data" --labels "$label" --heights-cm 15,10 --trials 5 --seed 1000 \
        --workers 1 --lag-cache "$out/tracking_lag.json" --out "$dest" > "$dest.log" 2>&1
}
names=("$@")
for ((i = 0; i < ${#names[@]}; i += 2)); do
    for name in "${names[@]:i:2}"; do (select_run "$name" && evaluate_run "$name") & done
    wait
done
echo "done: $out/selection/*/table.md"
