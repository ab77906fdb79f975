#!/bin/bash
# Needs the beat-paced campaign first: vfil reproduce --out runs/beat3/out --train-seeds 3 --operator-pace beat
# The probe that chooses the recipe: training labels only (0.4/0.6/0.8 Hz), the demonstrated
# heights and two undemonstrated ones (11.5, 13.5 cm; not the 12.5 cm reported), trial seed 1000
# (the evaluation's is 0), 2 trials per cell = 24 trials per candidate.
cd "$(dirname "$0")/.."
mkdir -p runs/height
for name in preset:runs/beat3/out/runs/vfil/seed_0 tn0.5:runs/height/vfil_tn0.5 tn0.0:runs/height/vfil_tn0.0; do
  tag=${name%%:*}; run=${name#*:}
  .venv/bin/vfil evaluate --vfil $run --methods vfil --data runs/beat3/out/demos \
    --labels 0.4,0.6,0.8 --heights-cm 10,11.5,13.5,15 --trials 2 --seed 1000 --quiet \
    --out runs/height/probe_$tag > runs/height/probe_$tag.log 2>&1
done
