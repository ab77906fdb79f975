"""Pooled figures of the label-noise probe over training seeds (docs/training.md, "Label noise
far beyond the labels").

usage: python scripts/label_noise_pool.py PROBE_DIR SEEDS_DIR
PROBE_DIR is scripts/label_noise_probe.sh's OUT (training seed 0: x2.2_{base,noise} and
far_{base,noise}, each with {lo,hi}_p); SEEDS_DIR is scripts/label_noise_seeds.sh's OUT (other
seeds: vfil_SIDE_sSEED_nNOISE_HZ). Prints one row per label noise and training seed, then the
pooled row, in scripts/probe_pool.py's columns.
"""

import sys
from pathlib import Path

from probe_pool import row

CELLS = {"lo": ("1.3", "1.05"), "hi": ("1.75", "0.32")}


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
        every: list[Path] = []
        seed0 = [probe / f"{p}_{tag}" / f"{side}_p" for p in ("x2.2", "far") for side in CELLS]
        found = {0: [d for d in seed0 if (d / "results.json").exists()]}
        for d in sorted(seeds.glob(f"vfil_*_s*_n{noise}_*")):
            if (d / "results.json").exists():
                seed = int(d.name.split("_")[2][1:])
                found.setdefault(seed, []).append(d)
        for seed, dirs in sorted(found.items()):
            print(row(f"label noise {noise}, seed {seed} ({len(dirs)} cells)", "VFIL", dirs))
            every += dirs
        print(row(f"**label noise {noise}, pooled**", "VFIL", every))


if __name__ == "__main__":
    main()
