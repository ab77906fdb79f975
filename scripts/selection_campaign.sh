#!/usr/bin/env bash
# Closed-loop checkpoint selection (issue 10 item 3) against the validation-loss `best`, in the
# paper's protocol, paired: the beat-paced campaign's runs (CAMPAIGN/runs/{vfil,cfil}/seed_N),
# each probed by `vfil select` at its training labels with the probe's own trial seeds (never
# the evaluation's), then RUN/selected evaluated on the campaign's trial seed 0 with its
# measured leads. Compare with `python scripts/paired_table.py CAMPAIGN/eval OUT/eval`.
# usage: CAMPAIGN=runs/beat3/out OUT=runs/select3 scripts/selection_campaign.sh
set -euo pipefail
campaign=${CAMPAIGN:-runs/beat3/out}
out=${OUT:-runs/select3}
vfil=.venv/bin/vfil
mkdir -p "$out/eval" "$out/logs"
select_run() {
    local run="$campaign/runs/$1/seed_$2"
    [ -f "$run/selected/checkpoint.json" ] || $vfil select "$run" --data "$campaign/demos" \
        --workers 1 --quiet > "$out/logs/select_$1_$2.log" 2>&1
}
for seed in 0 1 2; do  # one method per core
    select_run vfil "$seed" &
    select_run cfil "$seed" &
    wait
done
for seed in 0 1 2; do
    dest="$out/eval/seed_$seed"
    [ -f "$dest/table.md" ] || $vfil evaluate --vfil "$campaign/runs/vfil/seed_$seed/selected" \
        --cfil "$campaign/runs/cfil/seed_$seed/selected" --methods vfil,cfil \
        --data "$campaign/demos" --seed 0 --lag-cache "$campaign/eval/tracking_lag.json" \
        --out "$dest" > "$out/logs/eval_$seed.log" 2>&1
done
echo "done: $out/eval/seed_*/table.md"
