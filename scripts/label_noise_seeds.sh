#!/usr/bin/env bash
# The label-noise probe again at more training seeds (docs/training.md, "Label noise far beyond
# the labels"): METHOD's label-edge models (default vfil; scripts/label_edge.sh's data) trained
# at SEED with label noise 1.0 and 3.0, given explicitly, then run by scripts/far_edge_probe.sh
# at the probe's cells: 2.2 x (lo at 1.3 Hz, hi at 1.75 Hz) and the far edge (lo at 1.05 Hz,
# hi at 0.32 Hz); 15 and 10 cm, 10 trials per cell, trial seed 1000. SIDES picks the models
# (default "lo hi").
# usage: EDGE=DIR OUT=DIR [METHOD=vfil|cfil] [SIDES="lo hi"] scripts/label_noise_seeds.sh SEED
#   Writes OUT/sSEED_nNOISE/METHOD_{lo,hi} (the runs) and OUT/sSEED_nNOISE/{x2.2,far}/{lo,hi}_p
#   (VFIL's evaluations; CFIL's {lo,hi}_p_cfil: label_noise_probe.sh's layout); python
#   scripts/label_noise_pool.py pools them with the seed-0 probe.
set -euo pipefail
edge=${EDGE:?set EDGE to the label-edge directory (runs/edge)}
out=${OUT:?set OUT}
seed=${1:?give the training seed}
method=${METHOD:-vfil}
vfil=.venv/bin/vfil
for noise in 1.0 3.0; do
    dir="$out/s${seed}_n$noise"
    mkdir -p "$dir"
    for side in ${SIDES:-lo hi}; do
        ln -sfn "$(realpath "$edge/demos_$side")" "$dir/demos_$side"
        run="$dir/${method}_$side"
        [ -f "$run/last/checkpoint.json" ] || $vfil train --data "$edge/demos_$side" \
            --method "$method" --seed "$seed" --label-noise "$noise" --quiet --out "$run" \
            > "$run.train.log" 2>&1 &
    done
done
wait
for noise in 1.0 3.0; do
    dir="$out/s${seed}_n$noise"
    EDGE=$dir OUT="$dir/x2.2" METHODS=$method SIDES=${SIDES:-lo hi} LO_HZ=1.3 HI_HZ=1.75 \
        scripts/far_edge_probe.sh p
    EDGE=$dir OUT="$dir/far" METHODS=$method SIDES=${SIDES:-lo hi} scripts/far_edge_probe.sh p
done
echo "done: $out"
