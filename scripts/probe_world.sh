#!/usr/bin/env bash
# A probe world of its own for choices about labels beyond the data: 18 demonstrations at
# 0.3 / 0.4 / 0.5 Hz (10 and 15 cm, 3 repeats, collection seed 7; no evaluation uses them),
# VFIL and CFIL trained on them (seed 0, each method's recipe), run at 0.875 Hz ("up": 1.75 x
# the fastest label, as 1.4 Hz is of the paper's 0.8) and 0.15 Hz ("down": half the slowest,
# as 0.2 Hz is of 0.4), 15 and 10 cm, TRIALS per cell (default 10), trial seed 1000; labels no
# evaluation table lists. docs/runtime.md, "The label input at the far edges". The lead is
# fixed (the world has no 0.6 Hz demonstration to replay): LEAD_UP / LEAD_DOWN default to the
# rig's tracking lag measured by replaying the paper data's 0.6 Hz demonstration at 0.875 and
# 0.15 Hz (vfil.eval.protocol.follower_tracking_lag on runs/repro_new/demos; the mean of 15 and
# 10 cm: +1.32 / +1.55 ms and -7.47 / -5.64 ms).
# usage: OUT=DIR [METHODS="vfil cfil"] [TRIALS=10] scripts/probe_world.sh NAME [OPTIONS...]
#   Writes OUT/demos, OUT/{vfil,cfil} (once) and OUT/{up,down}_NAME[_cfil].
set -euo pipefail
out=${OUT:-runs/probe_world}
name=${1:?name the variant}; shift
vfil=.venv/bin/vfil
mkdir -p "$out"
[ -f "$out/demos/dataset.json" ] || $vfil collect --out "$out/demos" --frequencies 0.3,0.4,0.5 \
    --seed 7 --quiet > "$out/collect.log" 2>&1
for method in ${METHODS:-vfil cfil}; do
    [ -f "$out/$method/best/checkpoint.json" ] || $vfil train --data "$out/demos" --method "$method" \
        --seed 0 --threads 1 --quiet --out "$out/$method" > "$out/train_$method.log" 2>&1 &
done
wait
for method in ${METHODS:-vfil cfil}; do
    tag=$([ "$method" = vfil ] && echo "$name" || echo "${name}_$method")
    for side in up down; do
        label=$([ $side = up ] && echo 0.875 || echo 0.15)
        lead=$([ $side = up ] && echo "${LEAD_UP:-1.4ms}" || echo "${LEAD_DOWN:--6.6ms}")
        dest="$out/${side}_$tag"
        [ -f "$dest/table.md" ] || $vfil evaluate "--$method" "$out/$method" --methods "$method" \
            --data "$out/demos" --labels "$label" --heights-cm 15,10 --trials "${TRIALS:-10}" \
            --seed 1000 "--lead=$lead" --quiet --out "$dest" "$@" \
            > "$dest.log" 2>&1
    done
done
echo "done: $out"
