#!/usr/bin/env bash
# The label-edge models of scripts/label_edge.sh (trained on 0.4 + 0.6 Hz and on 0.6 + 0.8 Hz)
# run far beyond their labels, at labels no evaluation table lists: lo at 1.05 Hz (1.75 x its
# fastest label, as 1.4 Hz is of the paper's 0.8) and hi at 0.32 Hz (0.53 x its slowest, as
# 0.2 Hz is half of 0.4). Trial seed 1000, 15 and 10 cm, TRIALS per cell (default 10). Each
# model's --data is its own training data. docs/runtime.md, "The label input at the far edges".
# LO_HZ and HI_HZ move the two labels (docs/runtime.md, "The servo's limit": 1.3 and 1.75 Hz).
# SIDES runs only some of the two models (default "lo hi").
# usage: EDGE=DIR OUT=DIR [METHODS="vfil cfil"] [TRIALS=10] [LO_HZ=1.05] [HI_HZ=0.32] [SIDES] \
#            scripts/far_edge_probe.sh NAME [OPTIONS...]
#   Writes OUT/{lo,hi}_NAME[_cfil]; python scripts/probe_pool.py OUT NAME pools them.
set -euo pipefail
edge=${EDGE:?set EDGE to the label-edge directory (runs/edge)}
out=${OUT:?set OUT}
name=${1:?name the variant}; shift
vfil=.venv/bin/vfil
mkdir -p "$out"
for method in ${METHODS:-vfil cfil}; do
    tag=$([ "$method" = vfil ] && echo "$name" || echo "${name}_$method")
    for side in ${SIDES:-lo hi}; do
        label=$([ $side = lo ] && echo "${LO_HZ:-1.05}" || echo "${HI_HZ:-0.32}")
        dest="$out/${side}_$tag"
        [ -f "$dest/table.md" ] || $vfil evaluate "--$method" "$edge/${method}_$side" \
            --methods "$method" --data "$edge/demos_$side" --labels "$label" --heights-cm 15,10 \
            --trials "${TRIALS:-10}" --seed 1000 --lag-cache "$out/tracking_lag.json" --quiet \
            --out "$dest" "$@" > "$dest.log" 2>&1
    done
done
echo "done: $out"
