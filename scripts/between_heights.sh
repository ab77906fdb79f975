#!/usr/bin/env bash
# Boards between the demonstrated heights (issue 10, item 6) with the default runtime: every
# training seed of a reproduce run, both methods, at heights no demonstration showed, the
# protocol's labels, trial seed 0. Then `python scripts/between_heights.py OUT` pools them.
# usage: RUN=DIR OUT=DIR [HEIGHTS=11.25,12.5,13.75] [TRIALS=2] scripts/between_heights.sh
#   RUN: a `vfil reproduce` output (RUN/runs/{vfil,cfil}[/seed_<s>], RUN/demos). Writes
#   OUT/seed_<s>/ (one `vfil evaluate` per training seed).
set -euo pipefail
run=${RUN:?set RUN to a reproduce output directory}
out=${OUT:?set OUT}
vfil=.venv/bin/vfil
mkdir -p "$out"
seeds=$(cd "$run/runs/vfil" && ls -d seed_* 2>/dev/null || echo .)
for seed in $seeds; do
    dest="$out/$([ "$seed" = . ] && echo seed_0 || echo "$seed")"
    [ -f "$dest/table.md" ] || $vfil evaluate --vfil "$run/runs/vfil/$seed" \
        --cfil "$run/runs/cfil/$seed" --methods vfil,cfil --data "$run/demos" \
        --heights-cm "${HEIGHTS:-11.25,12.5,13.75}" --trials "${TRIALS:-2}" --seed 0 \
        --lag-cache "$out/tracking_lag.json" --quiet --out "$dest" "$@" > "$dest.log" 2>&1
done
echo "done: $out"
