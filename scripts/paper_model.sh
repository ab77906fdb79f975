#!/usr/bin/env bash
# The paper-size model (8 x 200, --preset paper) on the CPU, trained once per method on the
# beat-paced demonstrations of the 3-seed quick campaign (runs/beat3/out, made by
# `vfil reproduce --out runs/beat3/out --train-seeds 3 --operator-pace beat`), each method with
# the paper preset's own recipe (no per-method recipe is defined for it), the epochs capped by
# EPOCHS to fit a session (the cosine schedule spans them), then the paper's protocol on
# the campaign's trial seeds (seed 0), paired with the quick models' evaluation there.
# Usage: scripts/paper_model.sh train|eval   (run from the repository root)
set -euo pipefail
DATA=${DATA:-runs/beat3/out/demos}
OUT=${OUT:-runs/paper}
EPOCHS=${EPOCHS:-30}
VFIL=.venv/bin/vfil
case "$1" in
train)
    mkdir -p "$OUT"
    # one core each, side by side; the same recipe for both methods; a run that has a last/
    # epoch is resumed from it (a session's end stops it: run this again)
    for m in vfil cfil; do
        resume=$([ -f "$OUT/$m/last/checkpoint.json" ] && echo --resume || true)
        /usr/bin/time -v $VFIL train --data "$DATA" --method $m --preset paper --epochs "$EPOCHS" \
            --threads 1 --seed 0 --out "$OUT/$m" --quiet $resume >>"$OUT/train_$m.log" 2>&1 &
    done
    wait
    ;;
eval)
    /usr/bin/time -v $VFIL evaluate --vfil "$OUT/vfil" --cfil "$OUT/cfil" --data "$DATA" \
        --methods vfil,cfil --seed 0 --out "$OUT/eval" >"$OUT/eval.log" 2>&1
    ;;
*) echo "usage: $0 train|eval" >&2; exit 2 ;;
esac
