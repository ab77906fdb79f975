"""Pooled table of scripts/between_heights.sh: successes (on tempo) per method and height.

usage: python scripts/between_heights.py OUT
Pools OUT/seed_*/results.json over the training seeds. Prints a markdown table: one row per
method and board height, the successes per label with the on-tempo count in brackets, the
total with its 95 % Wilson interval, and the failures' reasons.
"""

import json
import sys
from collections import Counter
from pathlib import Path

from vfil.eval.statistics import wilson_interval


def main() -> None:
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    out = Path(sys.argv[1])
    files = sorted(out.glob("seed_*/results.json"))
    records = [r for f in files for r in json.loads(f.read_text())]
    if not records:
        raise SystemExit(f"{out}: no seed_*/results.json")
    labels = sorted({r["f_label"] for r in records})
    print("| method | board | " + " | ".join(f"{f:g} Hz" for f in labels) + " | total | failures |")
    print("|---|---|" + "---|" * len(labels) + "---|---|")
    for method in sorted({r["method"] for r in records}, key=lambda m: m != "vfil"):
        for height in sorted({r["height_cm"] for r in records}):
            cell = [r for r in records if r["method"] == method and r["height_cm"] == height]
            per_label = []
            for f in labels:
                rs = [r for r in cell if r["f_label"] == f]
                ok = sum(r["success"] for r in rs)
                per_label.append(f"{ok}/{len(rs)} ({sum(r['on_tempo'] for r in rs)})")
            ok = sum(r["success"] for r in cell)
            low, high = wilson_interval(ok, len(cell))
            reasons = Counter(r["reason"] for r in cell if not r["success"])
            why = ", ".join(f"{n} {reason}" for reason, n in reasons.most_common()) or "–"
            print(
                f"| {method.upper()} | {height:g} cm | "
                + " | ".join(per_label)
                + f" | {ok}/{len(cell)} ({100 * low:.0f}–{100 * high:.0f} %) | {why} |"
            )


if __name__ == "__main__":
    main()
