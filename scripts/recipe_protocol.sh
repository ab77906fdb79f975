#!/usr/bin/env bash
# The paper's protocol for a recipe that scripts/recipe_campaign.sh chose at the training labels:
# OUT/runs/M_sS_NAME evaluated on the campaign's trial seed 0 with its measured leads, so that it
# pairs trial for trial with the campaign's own evaluation. One seed per core.
# usage: CAMPAIGN=runs/beat3/out OUT=runs/recipes scripts/recipe_protocol.sh NAME METHOD
# Writes OUT/eval_NAME_METHOD/seed_S/. Compare with
# `python scripts/paired_table.py CAMPAIGN/eval OUT/eval_NAME_METHOD`.
set -euo pipefail
campaign=${CAMPAIGN:-runs/beat3/out}
out=${OUT:-runs/recipes}
name=$1; method=$2
vfil=.venv/bin/vfil
mkdir -p "$out/eval_${name}_$method"
for seed in ${SEEDS:-0 1 2}; do
    dest="$out/eval_${name}_$method/seed_$seed"
    [ -f "$dest/table.md" ] || $vfil evaluate "--$method" "$out/runs/${method}_s${seed}_$name" \
        --methods "$method" --data "$campaign/demos" --seed 0 --workers 1 \
        --lag-cache "$campaign/eval/tracking_lag.json" --out "$dest" > "$dest.log" 2>&1 &
    [ "$(jobs -r | wc -l)" -lt 2 ] || wait -n
done
wait
echo "done: $out/eval_${name}_$method/seed_*/table.md"
