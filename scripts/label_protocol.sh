#!/usr/bin/env bash
# The paper's protocol with the label input clamped to the training labels, on the checkpoints
# and trial seeds of the 3-seed beat-paced campaign (runs/beat3/out, made by `vfil reproduce
# --out runs/beat3/out --train-seeds 3 --operator-pace beat`): one thing changed against that
# campaign's eval/ (label input commanded). Then the paired table and the pooled Table I.
# usage: scripts/label_protocol.sh [OUT]      (from the repository root; default runs/label)
set -euo pipefail
src=runs/beat3/out
out=${1:-runs/label}
mkdir -p "$out"
for s in 0 1 2; do
    [ -f "$out/seed_$s/results.json" ] || .venv/bin/vfil evaluate \
        --vfil "$src/runs/vfil/seed_$s" --cfil "$src/runs/cfil/seed_$s" --data "$src/demos" \
        --methods vfil,cfil --seed 0 --label-input clamped \
        --lag-cache "$src/eval/tracking_lag.json" --out "$out/seed_$s" > "$out/seed_$s.log" 2>&1
done
.venv/bin/python scripts/paired_table.py "$src/eval" "$out" "$out/pooled/table.md" | tee "$out/paired.md"
