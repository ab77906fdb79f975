#!/usr/bin/env bash
# The label-noise probe again at more training seeds (docs/training.md, "Label noise far beyond
# the labels"): VFIL's label-edge models (scripts/label_edge.sh's data) trained at SEED with
# label noise 1.0 and 3.0, given explicitly, then run at the probe's cells: lo (0.4 + 0.6 Hz) at
# 1.3 and 1.05 Hz, hi (0.6 + 0.8 Hz) at 1.75 and 0.32 Hz; 15 and 10 cm, 10 trials per cell,
# trial seed 1000. SIDES picks the models (default "lo hi").
# usage: EDGE=DIR OUT=DIR [SIDES="lo hi"] scripts/label_noise_seeds.sh SEED
#   Writes OUT/vfil_{lo,hi}_sSEED_n{1.0,3.0} (the runs) and OUT/vfil_SIDE_sSEED_nN_HZ (the
#   evaluations); python scripts/label_noise_pool.py pools them with the seed-0 probe.
set -euo pipefail
edge=${EDGE:?set EDGE to the label-edge directory (runs/edge)}
out=${OUT:?set OUT}
seed=${1:?give the training seed}
vfil=.venv/bin/vfil
mkdir -p "$out"
for side in ${SIDES:-lo hi}; do
    for noise in 1.0 3.0; do
        run="$out/vfil_${side}_s${seed}_n$noise"
        [ -f "$run/last/checkpoint.json" ] || $vfil train --data "$edge/demos_$side" \
            --method vfil --seed "$seed" --label-noise "$noise" --quiet --out "$run" \
            > "$run.train.log" 2>&1 &
    done
done
wait
for side in ${SIDES:-lo hi}; do
    labels=$([ "$side" = lo ] && echo "1.3 1.05" || echo "1.75 0.32")
    for noise in 1.0 3.0; do
        for hz in $labels; do
            dest="$out/vfil_${side}_s${seed}_n${noise}_$hz"
            [ -f "$dest/table.md" ] || $vfil evaluate --vfil "$out/vfil_${side}_s${seed}_n$noise" \
                --methods vfil --data "$edge/demos_$side" --labels "$hz" --heights-cm 15,10 \
                --trials 10 --seed 1000 --lag-cache "$out/tracking_lag.json" --quiet \
                --out "$dest" > "$dest.log" 2>&1
        done
    done
done
echo "done: $out"
