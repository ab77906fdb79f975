#!/usr/bin/env bash
# The paper-size model (8 x 200, --preset paper) on the CPU, trained once per method, the epochs
# capped by EPOCHS to fit a session (the cosine schedule spans them), then the paper's protocol
# on the campaign's trial seeds (seed 0), paired with the quick models' evaluation there.
# Defaults: the beat-paced demonstrations of the 3-seed quick campaign (runs/beat3/out, made by
# `vfil reproduce --out runs/beat3/out --train-seeds 3 --operator-pace beat`), the paper
# preset's own recipe for both methods.
# Usage: scripts/paper_model.sh train|eval|select|pair   (run from the repository root)
#   select: `vfil select` over each run's snapshots, then the protocol on RUN/selected.
#   METHODS (default "vfil cfil") picks the methods; TRAIN_ARGS adds `vfil train` options for
#   both, TRAIN_ARGS_vfil / TRAIN_ARGS_cfil for one; CAMPAIGN is the quick campaign whose
#   demonstrations, measured leads and seed-0 evaluation are used (BASE: another evaluation of
#   the quick seed-0 models to pair with, in the layout of `vfil evaluate`). The later stop's
#   run, each method with its quick recipe (docs/training.md, "The paper-size model on the
#   guard-and-servo runtime"):
#   CAMPAIGN=runs/seeds3 OUT=runs/paper_s3 EPOCHS=24 TRAIN_ARGS="--snapshot-every 4" \
#       TRAIN_ARGS_vfil="--feedback-passes 2" TRAIN_ARGS_cfil="--average-observations on" \
#       scripts/paper_model.sh train   (then eval, select; pair with BASE=runs/paper_s3/base)
set -euo pipefail
CAMPAIGN=${CAMPAIGN:-runs/beat3/out}
DATA=${DATA:-$CAMPAIGN/demos}
OUT=${OUT:-runs/paper}
EPOCHS=${EPOCHS:-30}
VFIL=.venv/bin/vfil
case "$1" in
train)
    mkdir -p "$OUT"
    # one core each, side by side, each with TRAIN_ARGS and its own; a run that has a last/
    # epoch is resumed from it (a session's end stops it: run this again)
    for m in ${METHODS:-vfil cfil}; do
        own="TRAIN_ARGS_$m"
        read -r -a extra <<< "${TRAIN_ARGS:-} ${!own:-}"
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
            --workers "${WORKERS:-2}" --lag-cache "$CAMPAIGN/eval/tracking_lag.json" \
            --out "$OUT/eval_$m" >"$OUT/eval_$m.log" 2>&1
    done
    ;;
select)
    # `vfil select` (the closed-loop probe at the training labels, trial seeds disjoint from the
    # evaluation's) over each run's snapshots and best, then the protocol on the winner
    for m in ${METHODS:-vfil cfil}; do
        /usr/bin/time -v $VFIL select "$OUT/$m" --data "$DATA" --workers "${WORKERS:-2}" \
            --quiet >"$OUT/select_$m.log" 2>&1
        $VFIL evaluate --$m "$OUT/$m/selected" --methods $m --data "$DATA" --seed 0 \
            --workers "${WORKERS:-2}" --lag-cache "$CAMPAIGN/eval/tracking_lag.json" --quiet \
            --out "$OUT/eval_${m}_selected" >"$OUT/eval_${m}_selected.log" 2>&1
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
    .venv/bin/python scripts/paired_table.py "${BASE:-$CAMPAIGN/eval/seed_0}" "$OUT/eval" | tee "$OUT/paired.md"
    ;;
*) echo "usage: $0 train|eval|select|pair" >&2; exit 2 ;;
esac
