#!/usr/bin/env bash
# Weight averaging, chosen where the evaluation never looks: the held-out-edge runs of
# scripts/label_edge.sh (trained on two of the three training labels) run at the third label,
# with their `best` checkpoint and with the mean of their last five snapshots
# (scripts/average_snapshots.py), paired: the same trial seed 1000, 15 and 10 cm, 5 per cell.
# usage: OUT=runs/edge scripts/average_probe.sh RUN_NAME...   (e.g. vfil_lo vfil_hi_s1 cfil_lo)
# Writes OUT/RUN/averaged and OUT/average/RUN_{best,averaged}/ (an evaluation each).
set -euo pipefail
out=${OUT:-runs/edge}
data=${DATA:-runs/beat3/out/demos}
py=.venv/bin/python; vfil=.venv/bin/vfil
mkdir -p "$out/average"
for name in "$@"; do
    run="$out/$name"
    method=${name%%_*}
    case $name in *_lo*) label=0.8 ;; *) label=0.4 ;; esac
    [ -f "$run/averaged/checkpoint.json" ] || $py scripts/average_snapshots.py "$run"
    for ckpt in best averaged; do
        dest="$out/average/${name}_$ckpt"
        [ -f "$dest/table.md" ] || $vfil evaluate "--$method" "$run/$ckpt" --methods "$method" \
            --data "$data" --labels "$label" --heights-cm 15,10 --trials 5 --seed 1000 \
            --workers "${WORKERS:-1}" --lag-cache "$out/tracking_lag.json" --out "$dest" \
            > "$dest.log" 2>&1
    done
done
echo "done: $out/average/*/table.md"
