#!/usr/bin/env bash
# The adapted lead (`vfil evaluate --adapt-lead`) against the default measured lead, paired: the
# same checkpoints, demonstrations and trial seeds, only the flag changed. PLAN=probe (default)
# is docs/training.md's choice probe (training labels 0.4/0.6/0.8 Hz, 15 and 10 cm, 3 trials,
# trial seed 1000); PLAN=protocol is the paper's (0.2/0.6/1.0/1.4 Hz, 5 trials, seed 0).
# usage: RUN=DIR OUT=DIR [PLAN=probe|protocol] scripts/adapt_lead_probe.sh METHOD [METHOD...]
#   RUN holds runs/M (or runs/M/seed_0) and demos, as `vfil reproduce --out RUN` writes them.
#   PERIODS (default 1) is --adapt-lead's integration time in motion periods.
#   Writes OUT/M_measured and OUT/M_adapted_PERIODS; then python scripts/paired_table.py
#   OUT/M_measured OUT/M_adapted_PERIODS.
set -euo pipefail
run=${RUN:?set RUN to a reproduce output directory}
out=${OUT:-runs/adapt}
plan=${PLAN:-probe}
periods=${PERIODS:-1}
vfil=.venv/bin/vfil
if [ "$plan" = probe ]; then args=(--labels 0.4,0.6,0.8 --trials 3 --seed 1000)
else args=(--labels 0.2,0.6,1.0,1.4 --trials 5 --seed 0); fi
mkdir -p "$out"
if [ ! -f "$out/tracking_lag.json" ] && [ -f "$run/eval/tracking_lag.json" ]; then
    cp "$run/eval/tracking_lag.json" "$out/tracking_lag.json"  # the run's measured leads
fi
for method in "$@"; do
    ckpt="$run/runs/$method"; [ -d "$ckpt/seed_0" ] && ckpt="$ckpt/seed_0"
    for variant in measured "adapted_$periods"; do
        extra=(); [ "$variant" = measured ] || extra=(--adapt-lead "$periods")
        dest="$out/${method}_$variant"
        [ -f "$dest/table.md" ] || $vfil evaluate "--$method" "$ckpt" --methods "$method" \
            --data "$run/demos" --heights-cm 15,10 "${args[@]}" "${extra[@]}" \
            --lag-cache "$out/tracking_lag.json" --quiet --out "$dest" > "$dest.log" 2>&1
    done
done
