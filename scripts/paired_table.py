"""Paired comparison of two evaluations of the same checkpoints on the same trial seeds.

usage: python scripts/paired_table.py A_DIR B_DIR [OUT.md]
A_DIR and B_DIR each hold seed_<s>/results.json (as `vfil reproduce --train-seeds K` writes
under eval/) or one results.json. Prints, per method, successes and on-tempo successes per
label (pooled over seeds and heights, 95 % Wilson interval on the totals), the mean and worst
achieved-frequency error of the successful trials per label, and the discordant pairs (trials
that succeed in one and fail in the other). With OUT.md, also pools B as `vfil reproduce` does
(table.md, statistics.json and frequencies_*.png beside OUT.md).
"""

import json
import sys
from pathlib import Path

from vfil.eval.statistics import wilson_interval
from vfil.eval.trial import TrialResult


def load(root: Path) -> dict[int, list[dict]]:
    seeds = sorted(root.glob("seed_*/results.json"))
    if not seeds:
        return {0: json.loads((root / "results.json").read_text())}
    return {int(p.parent.name.split("_")[1]): json.loads(p.read_text()) for p in seeds}


def key(r: dict) -> tuple:
    return (r["method"], r["height_cm"], r["f_label"], r["trial"], r["seed"])


def summary(rows: list[dict], labels: list[float]) -> str:
    cells, errs = [], []
    for f in labels:
        at = [r for r in rows if r["f_label"] == f]
        ok = [r for r in at if r["success"]]
        e = [100 * (r["achieved_frequency_hz"] / f - 1) for r in ok]
        cells.append(f"{len(ok)}/{len(at)} ({sum(r['on_tempo'] for r in at)})")
        worst = max(e, key=abs) if e else float("nan")
        errs.append(f"{sum(e) / len(e):+.1f} / {worst:+.0f}" if e else "–")
    k, n = sum(r["success"] for r in rows), len(rows)
    lo, hi = wilson_interval(k, n)
    t = sum(r["on_tempo"] for r in rows)
    return (
        " | ".join(cells)
        + f" | **{k}/{n}** ({100 * lo:.0f}–{100 * hi:.0f} %), on tempo {t} | "
        + " | ".join(errs)
    )


def main() -> None:
    a_dir, b_dir = Path(sys.argv[1]), Path(sys.argv[2])
    a, b = load(a_dir), load(b_dir)
    seeds = sorted(set(a) & set(b))
    ra = {(*key(r), s): r for s in seeds for r in a[s]}
    rb = {(*key(r), s): r for s in seeds for r in b[s]}
    common = sorted(set(ra) & set(rb))
    labels = sorted({k[2] for k in common})
    head = " | ".join(f"{f:g} Hz" for f in labels)
    errs = " | ".join(f"err {f:g} Hz" for f in labels)
    print(f"seeds {seeds}; {len(common)} paired trials\n")
    print(f"| method | run | {head} | total (on tempo) | {errs} |")
    print("|---" * (3 + 2 * len(labels)) + "|")
    for method in ("vfil", "cfil"):
        ks = [k for k in common if k[0] == method]
        if not ks:
            continue
        for name, rs in ((str(a_dir), ra), (str(b_dir), rb)):
            print(f"| {method} | {name} | " + summary([rs[k] for k in ks], labels) + " |")
        gain = sum(not ra[k]["success"] and rb[k]["success"] for k in ks)
        loss = sum(ra[k]["success"] and not rb[k]["success"] for k in ks)
        print(
            f"| {method} | discordant | {gain} fail→success, {loss} success→fail |"
            + " |" * (2 * len(labels))
        )
    if len(sys.argv) > 3:
        from vfil.reproduce import ReproduceConfig, write_pooled

        out = Path(sys.argv[3]).parent
        by_seed = {s: [TrialResult(**r) for r in b[s]] for s in seeds}
        write_pooled(out, by_seed, ReproduceConfig(out=out, train_seeds=len(seeds)))
        print(f"\npooled {b_dir}: {out / 'table.md'}")


if __name__ == "__main__":
    main()
