"""Pooled probe figures of runtime variants (scripts/runtime_probe.sh's layout), one row each.

usage: python scripts/probe_pool.py OUT VARIANT [VARIANT ...]
VFIL pools OUT/train_V, OUT/lo_V and OUT/hi_V (18 + 10 + 10 trials), CFIL OUT/train_V_cfil
(18) where it exists. Prints a markdown table: successes with their 95 % Wilson interval, on
tempo (±10 %), successes within ±5 % and ±3 % of the label, and the mean and worst |error| of
the achieved frequency of the successful trials.
"""

import json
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
        vfil = [out / f"{part}_{name}" for part in ("train", "lo", "hi")]
        if all((d / "results.json").exists() for d in vfil):
            print(row(name, "VFIL", vfil))
        cfil = out / f"train_{name}_cfil"
        if (cfil / "results.json").exists():
            print(row(name, "CFIL", [cfil]))


if __name__ == "__main__":
    main()
