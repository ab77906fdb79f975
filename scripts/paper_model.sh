#!/usr/bin/env bash
# The paper-size model (8 x 200, --preset paper) on the CPU, trained once per method on the
# beat-paced demonstrations of the 3-seed quick campaign (runs/beat3/out, made by
# `vfil reproduce --out runs/beat3/out --train-seeds 3 --operator-pace beat`), each method with
# the paper preset's own recipe (no per-method recipe is defined for it), the epochs capped by
# EPOCHS to fit a session (the cosine schedule spans them), then the paper's protocol on
# the campaign's trial seeds (seed 0), paired with the quick models' evaluation there.
# Usage: scripts/paper_model.sh train|eval|pair   (run from the repository root)
#   METHODS (default "vfil cfil") picks the methods, TRAIN_ARGS adds `vfil train` options, e.g.
#   OUT=runs/paper_fb2 METHODS=vfil TRAIN_ARGS="--feedback-passes 2" nice -n 19 \
#       scripts/paper_model.sh train   (VFIL with its quick recipe's two self-feedback passes)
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
    read -r -a extra <<< "${TRAIN_ARGS:-}"
    for m in ${METHODS:-vfil cfil}; do
        resume=$([ -f "$OUT/$m/last/checkpoint.json" ] && echo --resume || true)
        /usr/bin/time -v $VFIL train --data "$DATA" --method $m --preset paper --epochs "$EPOCHS" \
            --threads 1 --seed 0 "${extra[@]}" --out "$OUT/$m" --quiet $resume \
            >>"$OUT/train_$m.log" 2>&1 &
    done
    wait
    ;;
eval)
    # each method on its own once its training ends (METHODS=vfil or cfil; default both), on
    # the campaign's trial seeds and measured leads; then the paired table against the quick
    # seed-0 models of the campaign (same demonstrations, same trial seeds, the size changed)
    for m in ${METHODS:-vfil cfil}; do
        /usr/bin/time -v $VFIL evaluate --$m "$OUT/$m" --methods $m --data "$DATA" --seed 0 \
            --workers "${WORKERS:-2}" --lag-cache runs/beat3/out/eval/tracking_lag.json \
            --out "$OUT/eval_$m" >"$OUT/eval_$m.log" 2>&1
    done
    ;;
pair)
    mkdir -p "$OUT/eval"
    .venv/bin/python - "$OUT" <<'PY'
import json, sys
from pathlib import Path
out = Path(sys.argv[1])
rows = [r for m in ("vfil", "cfil") for r in json.loads((out / f"eval_{m}" / "results.json").read_text())]
(out / "eval" / "results.json").write_text(json.dumps(rows, indent=1))
PY
    .venv/bin/python scripts/paired_table.py runs/beat3/out/eval/seed_0 "$OUT/eval" | tee "$OUT/paired.md"
    ;;
*) echo "usage: $0 train|eval|pair" >&2; exit 2 ;;
esac
