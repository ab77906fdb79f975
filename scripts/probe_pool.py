"""Pooled probe figures of runtime variants (scripts/runtime_probe.sh's layout), one row each.

usage: python scripts/probe_pool.py OUT VARIANT [VARIANT ...]
VFIL pools those of OUT/train_V, OUT/lo_V and OUT/hi_V that exist (18 + 10 + 10 trials in
runtime_probe.sh; lo and hi alone in far_edge_probe.sh), CFIL likewise OUT/*_V_cfil. For the
layout of scripts/speed_edge_probe.sh (OUT/up_s<seed>_V, OUT/down_s<seed>_V) VFIL's rows are
twice the speed ("up"), half ("down") and both, pooled over the seeds.
Prints a markdown table: successes with their 95 % Wilson interval, on tempo (±10 %),
successes within ±5 % and ±3 % of the label, and the mean and worst |error| of the achieved
frequency of the successful trials.
"""

import json
import re
import sys
from pathlib import Path

from vfil.eval.statistics import wilson_interval


def row(name: str, method: str, dirs: list[Path]) -> str:
    rows = [r for d in dirs for r in json.loads((d / "results.json").read_text())]
    ok = [r for r in rows if r["success"]]
    err = [100 * abs(r["achieved_frequency_hz"] / r["f_label"] - 1) for r in ok]
    low, high = wilson_interval(len(ok), len(rows))
    within = [sum(e <= b for e in err) for b in (5, 3)]
    mean = f"{sum(err) / len(err):.1f}" if err else "–"
    worst = f"{max(err):.0f}" if err else "–"
    on_tempo = sum(r["on_tempo"] for r in rows)
    return (
        f"| {name} | {method} | {len(ok)}/{len(rows)} ({100 * low:.0f}–{100 * high:.0f} %) | "
        f"{on_tempo} | {within[0]} | {within[1]} | {mean} / {worst} % |"
    )


def main() -> None:
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    out = Path(sys.argv[1])
    print(
        "| variant | method | successes | on tempo | within ±5 % | within ±3 % "
        "| mean / worst \\|error\\| |"
    )
    print("|---|---|---|---|---|---|---|")
    for name in sys.argv[2:]:
        sides = {
            side: sorted(
                d
                for d in out.glob(f"{side}_s*_{name}")
                if re.fullmatch(rf"{side}_s\d+_{re.escape(name)}", d.name)
            )
            for side in ("up", "down")
        }
        for side, dirs in (*sides.items(), ("both", sides["up"] + sides["down"])):
            dirs = [d for d in dirs if (d / "results.json").exists()]
            if dirs:
                print(row(f"{name} ({side})", "VFIL", dirs))
        vfil = [out / f"{part}_{name}" for part in ("train", "lo", "hi")]
        vfil = [d for d in vfil if (d / "results.json").exists()]
        if vfil:
            print(row(name, "VFIL", vfil))
        cfil = [out / f"{part}_{name}_cfil" for part in ("train", "lo", "hi")]
        cfil = [d for d in cfil if (d / "results.json").exists()]
        if cfil:
            print(row(name, "CFIL", cfil))


if __name__ == "__main__":
    main()
