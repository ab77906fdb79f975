#!/bin/bash
# Needs the beat-paced campaign first: vfil reproduce --out runs/beat3/out --train-seeds 3 --operator-pace beat
# The same comparison with training seed 1 (the campaign's 18-demonstration seed-1 run against
# a 27-demonstration seed-1 run), the same plan and trial seeds as scripts/height_coverage.sh.
set -e
cd "$(dirname "$0")/.."
mkdir -p runs/h3
.venv/bin/vfil evaluate --vfil runs/beat3/out/runs/vfil/seed_1 --methods vfil --data runs/beat3/out/demos \
  --heights-cm 15,10,11.25,13.75 --trials 3 --seed 0 --workers 1 --quiet --out runs/h3/eval_h2_seed1 > runs/h3/eval_h2_seed1.log 2>&1 &
.venv/bin/vfil train --data runs/h3/demos --method vfil --preset quick --seed 1 --out runs/h3/vfil_seed1 --quiet
wait
.venv/bin/vfil evaluate --vfil runs/h3/vfil_seed1 --methods vfil --data runs/beat3/out/demos \
  --heights-cm 15,10,11.25,13.75 --trials 3 --seed 0 --quiet --out runs/h3/eval_h3_seed1
