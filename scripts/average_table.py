"""The paired table of scripts/average_probe.sh: best against averaged, per run and pooled.

usage: python scripts/average_table.py [OUT/average]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from vfil.eval.statistics import wilson_interval


def _load(path: Path) -> list[dict]:
    return json.loads((path / "results.json").read_text())


def main() -> None:
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/edge/average")
    names = sorted({p.name.rsplit("_", 1)[0] for p in root.iterdir() if p.is_dir()})
    pooled: dict[str, dict[str, list]] = {}
    print("| run | label | best | averaged | discordant (best only / averaged only) |")
    print("|---|---|---|---|---|")
    for name in names:
        if not all((root / f"{name}_{c}" / "results.json").is_file() for c in ("best", "averaged")):
            continue
        best, avg = _load(root / f"{name}_best"), _load(root / f"{name}_averaged")
        pairs = list(zip(best, avg, strict=True))
        assert all(a["seed"] == b["seed"] for a, b in pairs), "not the same trials"
        method = name.split("_")[0]
        for key, rows in (("best", best), ("averaged", avg)):
            pooled.setdefault(method, {}).setdefault(key, []).extend(rows)
        cells = []
        for rows in (best, avg):
            ok = [r for r in rows if r["success"]]
            err = [abs(r["achieved_frequency_hz"] / r["f_label"] - 1) for r in ok]
            mean = f", |err| {100 * sum(err) / len(err):.1f} %" if err else ""
            cells.append(
                f"{len(ok)}/{len(rows)} ({sum(r['on_tempo'] for r in rows)} on tempo{mean})"
            )
        lost = sum(a["success"] and not b["success"] for a, b in pairs)
        gained = sum(b["success"] and not a["success"] for a, b in pairs)
        print(f"| {name} | {best[0]['f_label']} Hz | {cells[0]} | {cells[1]} | {lost} / {gained} |")
    for method, by in pooled.items():
        parts = []
        for key in ("best", "averaged"):
            rows = by[key]
            k, n = sum(r["success"] for r in rows), len(rows)
            lo, hi = wilson_interval(k, n)
            parts.append(f"{key} {k}/{n} ({100 * lo:.0f}–{100 * hi:.0f} %)")
        print(f"\n{method}: " + ", ".join(parts))


if __name__ == "__main__":
    main()
