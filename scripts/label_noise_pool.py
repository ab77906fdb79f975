"""Pooled figures of the label-noise probe over training seeds (docs/training.md, "Label noise
far beyond the labels").

usage: python scripts/label_noise_pool.py PROBE_DIR SEEDS_DIR [vfil|cfil]
PROBE_DIR is scripts/label_noise_probe.sh's OUT (training seed 0: x2.2_{base,noise} and
far_{base,noise}, each with {lo,hi}_p, CFIL's {lo,hi}_p_cfil); SEEDS_DIR is
scripts/label_noise_seeds.sh's OUT for that method (other seeds: sSEED_nNOISE/{x2.2,far}/
{lo,hi}_p[_cfil]). Prints one row per label noise and training seed, then the pooled row, in
scripts/probe_pool.py's columns. The method defaults to vfil.
"""

import sys
from pathlib import Path

from probe_pool import row


def cells(root: Path, suffix: str = "", method: str = "vfil") -> list[Path]:
    """The four cells under ``root``: {x2.2,far}{suffix}/{lo,hi}_p (CFIL's {lo,hi}_p_cfil)."""
    tag = "p" if method == "vfil" else f"p_{method}"
    return [
        root / f"{probe}{suffix}" / f"{side}_{tag}"
        for probe in ("x2.2", "far")
        for side in ("lo", "hi")
    ]


def main() -> None:
    if len(sys.argv) not in (3, 4) or sys.argv[3:] not in ([], ["vfil"], ["cfil"]):
        raise SystemExit(__doc__)
    probe, seeds = Path(sys.argv[1]), Path(sys.argv[2])
    method = (sys.argv[3:] or ["vfil"])[0]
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
            found = cells(root, f"_{tag}" if seed == 0 else "", method)
            dirs = [d for d in found if (d / "results.json").exists()]
            name = f"label noise {noise}, seed {seed} ({len(dirs)} cells)"
            print(row(name, method.upper(), dirs))
            every += dirs
        print(row(f"**label noise {noise}, pooled**", method.upper(), every))


if __name__ == "__main__":
    main()
