#!/usr/bin/env bash
# Boards between the demonstrated heights, with ensembles (docs/training.md, "Boards between
# the demonstrated heights"). Needs the beat-paced campaign (runs/beat3/out), the ensembles of
# scripts/ensemble_campaign.sh (runs/ensemble/ens/vfil_e0) and the 27 demonstrations of
# scripts/height_coverage.sh (runs/h3/demos, runs/h3/vfil = seed 0, runs/h3/vfil_seed1).
# Trains seed 2 on the 27, makes the ensemble of seeds 0-2 of the 27, and evaluates it beside
# the 18-demonstration ensemble of seeds 0-2 on the plan of height_coverage.sh: the protocol's
# labels at 10 and 15 cm and at 11.25 and 13.75 cm (which no run saw), 3 trials, trial seed 0.
set -euo pipefail
cd "$(dirname "$0")/.."
vfil=.venv/bin/vfil
mkdir -p runs/h3
[ -f runs/h3/vfil_seed2/best/checkpoint.json ] || $vfil train --data runs/h3/demos \
    --method vfil --preset quick --seed 2 --out runs/h3/vfil_seed2 --quiet
[ -f runs/h3/ens_e0/ensemble.json ] || $vfil ensemble runs/h3/vfil runs/h3/vfil_seed1 \
    runs/h3/vfil_seed2 --out runs/h3/ens_e0
for tag in h2ens:runs/ensemble/ens/vfil_e0 h3ens:runs/h3/ens_e0; do
    name=${tag%%:*}; run=${tag#*:}
    [ -f "runs/h3/eval_$name/table.md" ] || $vfil evaluate --vfil "$run" --methods vfil \
        --data runs/beat3/out/demos --heights-cm 15,10,11.25,13.75 --trials 3 --seed 0 \
        --workers 1 --quiet --out "runs/h3/eval_$name" > "runs/h3/eval_$name.log" 2>&1 &
done
wait
