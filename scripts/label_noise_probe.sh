#!/usr/bin/env bash
# The label-noise probe (docs/training.md, "Label noise far beyond the labels"): each method's
# label-edge models (scripts/label_edge.sh: trained on 0.4 + 0.6 Hz and on 0.6 + 0.8 Hz)
# retrained with --label-noise NOISE, everything else their recipe's, then run far beyond their
# labels at labels no evaluation table lists: 2.2 x (lo at 1.3 Hz, hi at 1.75 Hz) and the far
# edge (lo at 1.05 Hz, hi at 0.32 Hz); trial seed 1000, 15 and 10 cm, 10 trials per cell.
# usage: EDGE=DIR OUT=DIR [METHODS="vfil cfil"] scripts/label_noise_probe.sh NOISE
#   EDGE holds demos_{lo,hi} and the baseline models, trained with label noise 1.0 (runs/edge,
#   trained before VFIL's recipe became 3.0; the script refuses others). Writes OUT/edge/M_{lo,hi}
#   (the retrained runs) and OUT/{x2.2,far}_{base,noise}/{lo,hi}_p[_cfil]; then
#   python scripts/probe_pool.py OUT/x2.2_noise p (and the others) pools them.
set -euo pipefail
edge=${EDGE:?set EDGE to the label-edge directory (runs/edge)}
out=${OUT:?set OUT}
noise=${1:?give the label noise to probe, e.g. 3.0}
methods=${METHODS:-vfil cfil}
vfil=.venv/bin/vfil
for method in $methods; do
    for side in lo hi; do
        base=$(.venv/bin/python -c "import json,sys; print(json.load(open(sys.argv[1]))['config']['label_noise_std'])" "$edge/${method}_$side/run.json")
        [ "$base" = 1.0 ] || { echo "$edge/${method}_$side has label noise $base, not 1.0" >&2; exit 2; }
    done
done
mkdir -p "$out/edge"
for side in lo hi; do ln -sfn "$(realpath "$edge/demos_$side")" "$out/edge/demos_$side"; done
for method in $methods; do
    for side in lo hi; do
        run="$out/edge/${method}_$side"
        [ -f "$run/last/checkpoint.json" ] || $vfil train --data "$edge/demos_$side" \
            --method "$method" --seed 0 --label-noise "$noise" --quiet --out "$run" \
            > "$run.train.log" 2>&1 &
    done
done
wait
for models in base noise; do
    source_edge=$([ $models = base ] && echo "$edge" || echo "$out/edge")
    EDGE=$source_edge OUT="$out/x2.2_$models" METHODS=$methods LO_HZ=1.3 HI_HZ=1.75 \
        scripts/far_edge_probe.sh p
    EDGE=$source_edge OUT="$out/far_$models" METHODS=$methods scripts/far_edge_probe.sh p
done
echo "done: $out"
