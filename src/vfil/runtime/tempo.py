"""Tempo servo: VFIL's clock corrected by the motion period the follower actually achieves.

VFIL runs the model every ``T_m = f0 / (f F)``: if the model's motion in normalized time were
exactly the demonstrations' f0, the follower would move at f. It does not quite — a policy that
runs 5 % slow at an unseen label (docs/runtime.md, "The label input") runs 5 % slow whatever the
delivery. A human operator keeps a metronome's tempo by listening and correcting; the runtime
owns the clock and can do the same: it measures each period of the follower's stroke and scales
the rate of normalized time by a gain g, so that the model steps every ``f0 / (f g F)`` and the
velocity scaling is ``f g / f0``. The label input stays f: the servo moves time, not the command.

Measurement. A Schmitt trigger on one follower joint angle (rad; the joint that sweeps the
stroke, the base yaw in the wiping task), with a hysteresis band in rad, finds the stroke's
turning points at 500 Hz: it fires when the angle has come back the band's width from its
latest extreme, where the angle moves fast (timing the flat extreme itself would be noisy). A
period is the time between two firings of the same kind (after a max, after a min: an
asymmetric stroke does not bias it). A period more than a factor
``plausible`` away from 1/f is not a wiping stroke (the approach, a stall) and is ignored.

Correction. Each accepted period P: ``log g += gain · log(P f)``, g bounded to
``[1/limit, limit]``: gain 1 would cancel a steady error in one period if the motion's period
scaled as 1/g; smaller gains average the stroke-to-stroke jitter. Turning points are found at
every control step; g changes the clock at the next model step (:meth:`ModelStepScheduler.retime`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = [
    "DEFAULT_TEMPO_HYSTERESIS_RAD",
    "DEFAULT_TEMPO_JOINT",
    "DEFAULT_TEMPO_LIMIT",
    "TempoServo",
]

DEFAULT_TEMPO_JOINT = 0
"""Joint whose angle the servo times (the base yaw: it sweeps the eraser along the board)."""
DEFAULT_TEMPO_HYSTERESIS_RAD = 0.1
"""Schmitt band (rad): 40 % of the base yaw's peak-to-peak stroke while wiping (≈ 0.25 rad),
above its swings while approaching and grasping (≤ 0.07 rad), which must not move the clock."""
DEFAULT_TEMPO_LIMIT = 2.0
"""g stays within [1/limit, limit]: the model runs at most twice as fast or half as fast as the
normalized time it was trained in. 1.25 (the first bound) was reached from 1.4 Hz on in the
sweeps, 1.5 (the second) from 1.5 Hz on; at 2.5 x beyond their fastest label the label-edge
models with 2.0 kept 106 of 120 trials within ±5 % against 82 with 1.5, 110 against 109
successes (docs/runtime.md, "The servo's limit")."""


@dataclass
class TempoServo:
    """Turning points of one joint angle → period of the stroke → the clock gain g."""

    f_label_hz: float
    """Commanded motion frequency f (Hz)."""
    gain: float
    """Fraction of each period's log error corrected (0 < gain <= 1)."""
    control_period_s: float
    """Control period ts (s): the time of one :meth:`observe`."""
    hysteresis_rad: float = DEFAULT_TEMPO_HYSTERESIS_RAD
    limit: float = DEFAULT_TEMPO_LIMIT
    """g stays within [1/limit, limit] (:data:`DEFAULT_TEMPO_LIMIT`)."""
    first_gain: float | None = None
    """Gain of the first accepted period (None: ``gain``). At 0.2 Hz a trial holds six strokes,
    and with gain 0.5 a steady error is halved only once a period."""
    plausible: float = 2.0
    """Periods outside [1/(plausible f), plausible/f] are not strokes and are ignored."""
    g: float = field(default=1.0, init=False)
    periods: int = field(default=0, init=False)
    """Periods accepted (each moved g)."""
    ignored: int = field(default=0, init=False)
    """Periods measured but outside the plausible band."""
    turns: int = field(default=0, init=False)
    """Turning points found: every firing of the trigger once the direction is known, the first
    of each kind too (which starts no period)."""

    def __post_init__(self) -> None:
        for name in ("f_label_hz", "control_period_s", "hysteresis_rad"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"TempoServo.{name}={value!r}: expected a finite value > 0")
        if not (0 < self.gain <= 1):
            raise ValueError(f"TempoServo.gain={self.gain!r}: expected 0 < gain <= 1")
        if self.first_gain is not None and not (0 < self.first_gain <= 1):
            raise ValueError(
                f"TempoServo.first_gain={self.first_gain!r}: expected None or 0 < gain <= 1"
            )
        for name in ("limit", "plausible"):
            value = getattr(self, name)
            if not (value > 1 and math.isfinite(value)):
                raise ValueError(f"TempoServo.{name}={value!r}: expected a finite value > 1")
        self._log_limit = math.log(self.limit)
        self._band = (
            1.0 / (self.plausible * self.f_label_hz),
            self.plausible / self.f_label_hz,
        )
        self.reset()

    def reset(self) -> None:
        """Start of a trial: g = 1, no turning point seen."""
        self.g = 1.0
        self.periods = 0
        self.ignored = 0
        self.turns = 0
        self._log_g = 0.0
        self._log_sum = 0.0
        self._direction = 0  # +1 rising (tracking a max), -1 falling (tracking a min), 0 unknown
        self._high = math.nan
        self._low = math.nan
        self._last = [-1, -1]  # control step of the latest firing after a min, after a max

    def observe(self, control_step: int, angle_rad: float) -> None:
        """One control step's joint angle (rad); updates g when a stroke period completes."""
        direction = self._direction
        if direction > 0:
            if angle_rad > self._high:
                self._high = angle_rad
            elif angle_rad < self._high - self.hysteresis_rad:
                self._turn(control_step, True)
                self._direction = -1
                self._low = angle_rad
        elif direction < 0:
            if angle_rad < self._low:
                self._low = angle_rad
            elif angle_rad > self._low + self.hysteresis_rad:
                self._turn(control_step, False)
                self._direction = 1
                self._high = angle_rad
        elif self._high != self._high:  # first sample (NaN): start both extremes here
            self._high = self._low = angle_rad
        else:
            self._high = max(self._high, angle_rad)
            self._low = min(self._low, angle_rad)
            # The first move beyond the band sets the direction. The extreme it leaves may be
            # only where the trial started, so it is no turning point.
            if angle_rad < self._high - self.hysteresis_rad:
                self._direction = -1
                self._low = angle_rad
            elif angle_rad > self._low + self.hysteresis_rad:
                self._direction = 1
                self._high = angle_rad

    def _turn(self, step: int, is_max: bool) -> None:
        self.turns += 1
        previous = self._last[is_max]
        self._last[is_max] = step
        if previous < 0:
            return
        period_s = (step - previous) * self.control_period_s
        low, high = self._band
        if not low <= period_s <= high:
            self.ignored += 1
            return
        gain = self.gain if self.periods or self.first_gain is None else self.first_gain
        log_g = self._log_g + gain * math.log(period_s * self.f_label_hz)
        self._log_g = min(max(log_g, -self._log_limit), self._log_limit)
        self.g = math.exp(self._log_g)
        self.periods += 1
        self._log_sum += self._log_g

    def diagnostics(self) -> dict[str, float | int]:
        """The gain the trial ended at, its geometric mean over accepted periods, the counts."""
        n = self.periods
        return {
            "gain": self.gain,
            "g_final": self.g,
            "g_mean": math.exp(self._log_sum / n) if n else math.nan,
            "periods": n,
            "ignored_periods": self.ignored,
        }
