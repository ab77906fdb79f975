#!/usr/bin/env bash
# The 120-trial protocol's wall time before and after a change, on the same checkpoints, trial
# seeds and measured leads (issue 12), and whether the two evaluations are the same run.
# Usage: scripts/evaluate_before_after.sh RUN BEFORE_COMMIT [OUT]   (from the repository root)
#   RUN: a `vfil reproduce --out RUN` directory (RUN/runs/{vfil,cfil}, RUN/demos,
#   RUN/eval/tracking_lag.json). BEFORE_COMMIT is checked out in a worktree under OUT and run
#   with this checkout's venv; ORDER="after before" runs this checkout first.
set -euo pipefail
RUN=$1
BEFORE=$2
OUT=${3:-runs/before_after}
mkdir -p "$OUT"
[ -d "$OUT/before_src" ] || git worktree add -f --detach "$OUT/before_src" "$BEFORE" >/dev/null
for who in ${ORDER:-before after}; do
    if [ "$who" = before ]; then src="$OUT/before_src/src"; else src="$PWD/src"; fi
    cp "$RUN/eval/tracking_lag.json" "$OUT/lag_$who.json"  # the same leads, none measured
    rm -rf "$OUT/$who"
    start=$(date +%s.%N)
    PYTHONPATH="$src" .venv/bin/python -m vfil.cli evaluate --vfil "$RUN/runs/vfil" \
        --cfil "$RUN/runs/cfil" --data "$RUN/demos" --seed 0 --workers 2 \
        --lag-cache "$OUT/lag_$who.json" --out "$OUT/$who" --quiet >"$OUT/$who.log" 2>&1
    end=$(date +%s.%N)
    echo "$who: $(python3 -c "print(f'{$end - $start:.1f}')") s ($(tail -1 "$OUT/$who.log"))" \
        | tee -a "$OUT/wall_time.txt"
done
.venv/bin/python scripts/same_evaluation.py "$OUT/before" "$OUT/after"
