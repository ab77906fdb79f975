#!/usr/bin/env bash
# VFIL with averaged observations in the paper's protocol, paired with the beat-paced campaign
# (runs/beat3/out: the same demonstrations, training seeds 0-2, trial seed 0, measured leads
# from its cache): only VFIL's --average-observations changed. Run after the choice made at the
# held-out edge (scripts/observation_edge.sh), never to make it.
# usage: CAMPAIGN=runs/beat3/out OUT=runs/obs3 scripts/observation_campaign.sh [SEED...]
set -euo pipefail
campaign=${CAMPAIGN:-runs/beat3/out}
out=${OUT:-runs/obs3}
vfil=.venv/bin/vfil
if [ $# -gt 0 ]; then seeds=("$@"); else seeds=(0 1 2); fi
mkdir -p "$out/runs/vfil" "$out/eval"
train() {
    local seed=$1 run="$out/runs/vfil/seed_$1"
    [ -f "$run/best/checkpoint.json" ] || $vfil train --data "$campaign/demos" --method vfil \
        --seed "$seed" --average-observations on --quiet --out "$run" > "$run.train.log" 2>&1
}
evaluate() {
    local seed=$1 dest="$out/eval/seed_$1"
    [ -f "$dest/table.md" ] || $vfil evaluate --vfil "$out/runs/vfil/seed_$seed/best" \
        --methods vfil --data "$campaign/demos" --seed 0 --workers "${WORKERS:-1}" \
        --lag-cache "$campaign/eval/tracking_lag.json" --out "$dest" > "$dest.log" 2>&1
}
# Two at a time on two cores; each evaluation right after its training.
running=0
for seed in "${seeds[@]}"; do
    (train "$seed" && evaluate "$seed") &
    running=$((running + 1))
    if [ "$running" -ge "${JOBS:-2}" ]; then wait -n; running=$((running - 1)); fi
done
wait
echo "done: $out/eval/seed_*/table.md"
