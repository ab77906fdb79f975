#!/bin/bash
# Needs the beat-paced campaign first: vfil reproduce --out runs/beat3/out --train-seeds 3 --operator-pace beat
# Recipe probe for generalization across board heights (issue 10 item 6): the quick VFIL recipe
# with torque-input noise 1.5 (preset; runs/beat3/out/runs/vfil/seed_0) against 0.5 and 0.0,
# everything else equal (seed 0, split seed 0, the beat-paced demonstrations of runs/beat3).
cd "$(dirname "$0")/.."
mkdir -p runs/height
for tn in 0.5 0.0; do
  nice -n 5 .venv/bin/vfil train --data runs/beat3/out/demos --method vfil --preset quick \
    --seed 0 --torque-noise $tn --out runs/height/vfil_tn$tn --quiet > runs/height/train_tn$tn.log 2>&1 &
done
wait
