"""Per-control-step cost of the command interpolation modes of Algorithm 2, against hold.

Run: python benchmarks/interpolation.py [--seconds 40] [--repeats 5] [--frequency 1.4]
Times ``ModelLeader.command`` over a simulated trial with a model that costs nothing (it returns
a precomputed output), so what is left is the runtime's own work per 2 ms control step: the
scheduler, the model-step bookkeeping and the interpolation. All modes are measured in the same
run, interleaved, best of ``--repeats``; the budget for interpolation is 5 µs per step over hold.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from vfil.control.joint import JointState
from vfil.runtime.interpolation import INTERPOLATIONS
from vfil.runtime.leaders import ModelLeader


class FreeModel:
    """A model whose step costs nothing: a fixed output."""

    def __init__(self) -> None:
        self.y = np.random.default_rng(0).normal(size=42)

    def reset(self) -> None:
        """Nothing to forget."""

    def step(self, x: np.ndarray) -> np.ndarray:
        """The fixed output."""
        return self.y


def _time(mode: str, f_hz: float, steps: int, lead_s: float) -> float:
    leader = ModelLeader(FreeModel(), "vfil", f_hz, interpolation=mode, lead_s=lead_s)
    state = JointState(np.zeros(7), np.zeros(7), np.zeros(7))
    leader.start(state)
    command = leader.command
    start = time.perf_counter()
    for k in range(steps):
        command(k, state)
    return (time.perf_counter() - start) / steps


def main() -> None:
    """Prints µs per control step for each mode and the extra over hold."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=40.0, help="simulated s per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--frequency", type=float, default=1.4, help="commanded f (Hz)")
    parser.add_argument("--lead", type=float, default=0.007, help="lead (s)")
    args = parser.parse_args()
    steps = round(args.seconds / 0.002)
    best = {(m, lead): np.inf for m in INTERPOLATIONS for lead in (0.0, args.lead)}
    for _ in range(args.repeats):
        for key in best:
            best[key] = min(best[key], _time(key[0], args.frequency, steps, key[1]))
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"numpy {np.__version__}; {steps} control steps at {args.frequency:g} Hz, "
        f"best of {args.repeats}"
    )
    hold = best[("hold", 0.0)]
    print(f"{'mode':<12} {'lead (ms)':>9} {'µs/step':>9} {'over hold':>10}")
    for (mode, lead), t in best.items():
        print(f"{mode:<12} {lead * 1e3:>9.1f} {t * 1e6:>9.2f} {(t - hold) * 1e6:>+10.2f}")


if __name__ == "__main__":
    main()
