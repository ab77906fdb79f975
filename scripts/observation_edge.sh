#!/usr/bin/env bash
# Averaged observations (issue 8 item 3) at the slow held-out edge, where the evaluation never
# looks: VFIL trained on the 0.6 and 0.8 Hz demonstrations only (OUT/demos_hi of
# scripts/label_edge.sh) with the follower's omega and tau averaged over one model period
# (--average-observations on), run at 0.4 Hz (f0/f = 1.5, the direction of 0.2 Hz), trial
# seed 1000, 15 and 10 cm x 5: paired with the sampled-observation runs OUT/vfil_hi[_sSEED]
# (their probe is OUT/average/vfil_hi[_sSEED]_best, scripts/average_probe.sh).
# usage: OUT=runs/edge scripts/observation_edge.sh SEED...
set -euo pipefail
out=${OUT:-runs/edge}
data=${DATA:-runs/beat3/out/demos}
vfil=.venv/bin/vfil
mkdir -p "$out/observations"
for seed in "$@"; do
    suffix=$([ "$seed" = 0 ] && echo "" || echo "_s$seed")
    run="$out/vfil_hi_avgobs$suffix"
    [ -f "$run/best/checkpoint.json" ] || $vfil train --data "$out/demos_hi" --method vfil \
        --seed "$seed" --average-observations on --quiet --out "$run" > "$run.train.log" 2>&1 &
done
wait
for seed in "$@"; do
    suffix=$([ "$seed" = 0 ] && echo "" || echo "_s$seed")
    dest="$out/observations/vfil_hi_avgobs$suffix"
    [ -f "$dest/table.md" ] || $vfil evaluate --vfil "$out/vfil_hi_avgobs$suffix/best" \
        --methods vfil --data "$data" --labels 0.4 --heights-cm 15,10 --trials 5 --seed 1000 \
        --workers "${WORKERS:-2}" --lag-cache "$out/tracking_lag.json" --out "$dest" > "$dest.log" 2>&1
done
echo "done: $out/observations/*/table.md"
