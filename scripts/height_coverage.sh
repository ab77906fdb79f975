#!/bin/bash
# Needs the beat-paced campaign first: vfil reproduce --out runs/beat3/out --train-seeds 3 --operator-pace beat
# Is the height failure one of data coverage? Nine more beat-paced demonstrations at 12.5 cm
# (seed 1), 27 in all, one VFIL quick run (seed 0), evaluated beside the 18-demonstration seed-0
# run on the same plan: the protocol's labels at 10 and 15 cm and at 11.25 and 13.75 cm, which
# neither saw, 3 trials per cell, trial seed 0.
set -e
cd "$(dirname "$0")/.."
mkdir -p runs/h3
.venv/bin/vfil collect --out runs/h3/demos125 --heights-cm 12.5 --operator-pace beat --seed 1 --quiet
.venv/bin/python - <<'PY'
from vfil.data import load_dataset, save_dataset
eps = load_dataset("runs/beat3/out/demos") + load_dataset("runs/h3/demos125")
save_dataset("runs/h3/demos", eps)
print(len(eps), "demonstrations")
PY
.venv/bin/vfil train --data runs/h3/demos --method vfil --preset quick --seed 0 --out runs/h3/vfil --quiet
for tag in h2:runs/beat3/out/runs/vfil/seed_0 h3:runs/h3/vfil; do
  name=${tag%%:*}; run=${tag#*:}
  .venv/bin/vfil evaluate --vfil $run --methods vfil --data runs/beat3/out/demos \
    --heights-cm 15,10,11.25,13.75 --trials 3 --seed 0 --quiet --out runs/h3/eval_$name
done
