"""Per-control-step cost of the command interpolation modes of Algorithm 2, against hold.

Run: python benchmarks/interpolation.py [--seconds 40] [--repeats 5] [--frequency 1.4]
Times ``ModelLeader.command`` over a simulated trial with a model that costs nothing (it returns
a precomputed output), so what is left is the runtime's own work per 2 ms control step: the
scheduler, the model-step bookkeeping and the interpolation. All modes are measured in the same
run, interleaved, best of ``--repeats``; the budget for interpolation is 5 µs per step over hold.
The follower's base yaw strokes at 0.95 f (the other joints still), so that the rows with the
tempo servo (``tempo 0.5``: ``--tempo-servo 0.5``) time its turning points and retime the clock
twice a period, as in a trial that runs 5 % slow; ``guard`` rows add the offset guard (the
command's angles kept within a bound of the follower's, ``--offset-guard``), ``release`` rows
the guard with its release (``--guard-release 1``), the evaluation's defaults being ``ramp``,
the lead, tempo 0.5 and the guard.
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


def _followers(f_hz: float, steps: int) -> list[JointState]:
    """The follower at each control step: the base yaw strokes ±0.15 rad at 0.95 f."""
    w = 2 * np.pi * 0.95 * f_hz
    t = 0.002 * np.arange(steps)
    states = []
    for k in range(steps):
        theta, omega = np.zeros(7), np.zeros(7)
        theta[0], omega[0] = 0.15 * np.sin(w * t[k]), 0.15 * w * np.cos(w * t[k])
        states.append(JointState(theta, omega, np.zeros(7)))
    return states


_GUARD = np.full(7, 0.01)  # rad: of the order of the demonstrations' largest offsets


def _time(
    mode: str,
    f_hz: float,
    followers: list[JointState],
    lead_s: float,
    tempo_gain: float,
    guard: str,
) -> float:
    leader = ModelLeader(
        FreeModel(),
        "vfil",
        f_hz,
        interpolation=mode,
        lead_s=lead_s,
        tempo_gain=tempo_gain,
        offset_limit_rad=None if guard == "off" else _GUARD,
        guard_release_s=1.0 if guard == "release" else 0.0,
    )
    leader.start(followers[0])
    command = leader.command
    start = time.perf_counter()
    for k, state in enumerate(followers):
        command(k, state)
    return (time.perf_counter() - start) / len(followers)


def main() -> None:
    """Prints µs per control step for each mode and the extra over hold."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=40.0, help="simulated s per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--frequency", type=float, default=1.4, help="commanded f (Hz)")
    parser.add_argument("--lead", type=float, default=0.007, help="lead (s)")
    args = parser.parse_args()
    steps = round(args.seconds / 0.002)
    followers = _followers(args.frequency, steps)
    best = {(m, lead, 0.0, "off"): np.inf for m in INTERPOLATIONS for lead in (0.0, args.lead)}
    for guard in ("off", "on", "release"):
        best |= {(m, args.lead, 0.5, guard): np.inf for m in INTERPOLATIONS}
    for _ in range(args.repeats):
        for key in best:
            best[key] = min(best[key], _time(key[0], args.frequency, followers, *key[1:]))
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"numpy {np.__version__}; {steps} control steps at {args.frequency:g} Hz, "
        f"best of {args.repeats}"
    )
    hold = best[("hold", 0.0, 0.0, "off")]
    print(
        f"{'mode':<12} {'lead (ms)':>9} {'tempo':>6} {'guard':>8} {'µs/step':>9} {'over hold':>10}"
    )
    for (mode, lead, gain, guard), t in best.items():
        tempo = f"{gain:g}" if gain else "off"
        print(
            f"{mode:<12} {lead * 1e3:>9.1f} {tempo:>6} {guard:>8} "
            f"{t * 1e6:>9.2f} {(t - hold) * 1e6:>+10.2f}"
        )


if __name__ == "__main__":
    main()
