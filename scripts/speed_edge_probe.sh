#!/usr/bin/env bash
# A runtime variant at twice and half the demonstrated speed, where the evaluation never looks.
# VFIL trained on the demonstrations of ONE training label and run at another training label,
# a factor 2 away: OUT/vfil_04 (0.4 Hz only) at 0.8 Hz, as 1.4 Hz is 1.75 x the fastest of
# the paper's labels; OUT/vfil_08 (0.8 Hz only) at 0.4 Hz, as 0.2 Hz is half the slowest. The
# label-edge probe of scripts/runtime_probe.sh extrapolates by 1.33 x and 0.67 x only, too
# little to show what a runtime does at the protocol's extremes. Each model's --data is its own
# training data (what a bound read from the data sees). Trial seed 1000, 15 and 10 cm,
# TRIALS per height (default 8); never the evaluation's labels (0.2/1.0/1.4 Hz) or seed (0).
# The lead is fixed: the rig's tracking lag is measured by replaying a 0.6 Hz demonstration,
# which one label's data lacks; LEAD_UP / LEAD_DOWN default to the lags measured on the full
# data at 0.8 and 0.4 Hz (runs/tempo/tracking_lag.json, the mean of the two heights).
# usage: DATA=DIR OUT=DIR [SEEDS="0 1"] [TRIALS=8] scripts/speed_edge_probe.sh NAME [OPTIONS...]
#   DATA: the 18 demonstrations (e.g. runs/repro_new/demos). Trains the models once
#   (OUT/vfil_{04,08}_s<seed>), then writes OUT/{up,down}_s<seed>_NAME; then
#   python scripts/probe_pool.py OUT NAME... pools them.
set -euo pipefail
data=${DATA:?set DATA to the dataset of the 18 demonstrations}
out=${OUT:-runs/edge2}
name=${1:?name the variant}; shift
py=.venv/bin/python; vfil=.venv/bin/vfil
mkdir -p "$out"
for label in 0.4 0.8; do
    tag=${label/./}
    [ -f "$out/demos_$tag/dataset.json" ] || $py scripts/dataset_subset.py "$data" "$out/demos_$tag" "$label"
done
for seed in ${SEEDS:-0 1}; do
    for tag in 04 08; do
        run="$out/vfil_${tag}_s$seed"
        [ -f "$run/best/checkpoint.json" ] || $vfil train --data "$out/demos_$tag" --method vfil \
            --seed "$seed" --threads 1 --quiet --out "$run" > "$run.train.log" 2>&1 &
    done
    wait
done
for seed in ${SEEDS:-0 1}; do
    for side in up down; do
        tag=$([ $side = up ] && echo 04 || echo 08)
        label=$([ $side = up ] && echo 0.8 || echo 0.4)
        lead=$([ $side = up ] && echo "${LEAD_UP:-0.7ms}" || echo "${LEAD_DOWN:--3.0ms}")
        dest="$out/${side}_s${seed}_$name"
        [ -f "$dest/table.md" ] || $vfil evaluate --vfil "$out/vfil_${tag}_s$seed" --methods vfil \
            --data "$out/demos_$tag" --labels "$label" --heights-cm 15,10 --trials "${TRIALS:-8}" \
            --seed 1000 "--lead=$lead" --quiet --out "$dest" "$@" \
            > "$dest.log" 2>&1
    done
done
echo "done: $out"
