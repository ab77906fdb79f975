"""Wall time to collect the paper's 18 demonstrations (40 s each) over the machine's cores.

Run: python benchmarks/collection.py [--workers N] [--seed 0]
Prints the total wall time, the time per demonstration, and the simulated-to-wall ratio. The
issue's target is under 2 minutes on the 2-core CI machine.
"""

from __future__ import annotations

import argparse
import os
import time

from vfil.teleop.collect import CollectionPlan, collect


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=None, help="default: one per core")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    plan = CollectionPlan(seed=args.seed)
    n = len(plan.specs())
    workers = args.workers or os.cpu_count() or 1
    start = time.perf_counter()
    episodes = collect(plan, workers=workers)
    wall = time.perf_counter() - start
    simulated = sum(e.duration_s for e in episodes)
    print(f"{n} demonstrations, {workers} workers, {os.cpu_count()} cores")
    print(f"wall time            {wall:8.1f} s   (target < 120 s on 2 cores)")
    print(f"per demonstration    {wall * workers / n:8.2f} s of one core")
    print(f"simulated / wall     {simulated / wall:8.1f} x  ({simulated:.0f} s simulated)")


if __name__ == "__main__":
    main()
