"""Pooled figures of the label-noise probe over training seeds (docs/training.md, "Label noise
far beyond the labels").

usage: python scripts/label_noise_pool.py PROBE_DIR SEEDS_DIR
PROBE_DIR is scripts/label_noise_probe.sh's OUT (training seed 0: x2.2_{base,noise} and
far_{base,noise}, each with {lo,hi}_p); SEEDS_DIR is scripts/label_noise_seeds.sh's OUT (other
seeds: sSEED_nNOISE/{x2.2,far}/{lo,hi}_p). Prints one row per label noise and training seed,
then the pooled row, in scripts/probe_pool.py's columns.
"""

import sys
from pathlib import Path

from probe_pool import row


def cells(root: Path, suffix: str = "") -> list[Path]:
    """The four cells under ``root``: {x2.2,far}{suffix}/{lo,hi}_p."""
    return [
        root / f"{probe}{suffix}" / f"{side}_p"
        for probe in ("x2.2", "far")
        for side in ("lo", "hi")
    ]


def main() -> None:
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    probe, seeds = Path(sys.argv[1]), Path(sys.argv[2])
    print(
        "| variant | method | successes | on tempo | within ±5 % | within ±3 % "
        "| mean / worst \\|error\\| |"
    )
    print("|---|---|---|---|---|---|---|")
    for noise, tag in (("1.0", "base"), ("3.0", "noise")):
        roots = {0: probe}
        roots |= {int(d.name.split("_")[0][1:]): d for d in seeds.glob(f"s*_n{noise}")}
        every: list[Path] = []
        for seed, root in sorted(roots.items()):
            found = cells(root, f"_{tag}") if seed == 0 else cells(root)
            dirs = [d for d in found if (d / "results.json").exists()]
            print(row(f"label noise {noise}, seed {seed} ({len(dirs)} cells)", "VFIL", dirs))
            every += dirs
        print(row(f"**label noise {noise}, pooled**", "VFIL", every))


if __name__ == "__main__":
    main()
