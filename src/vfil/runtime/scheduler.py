"""Model-step scheduler of Algorithm 2: when the learning model steps inside the control loop.

The control loop runs at a fixed period ``ts`` (2 ms) and owns the clock; it calls
:meth:`ModelStepScheduler.tick` once per control step.  The learning model steps when the time since
its last step plus the carried remainder reaches the model period ``T_m = f0 / (f * F)`` (VFIL) or
``1 / F`` (CFIL).  The scheduler knows nothing of models or robots.

Conventions
-----------
* **Tick 0 steps.**  By default (``step_at_start=True``) model step 0 fires at control step 0, the
  start of the trial, so the model's first input is the robot's state at t = 0 -- as in training,
  where every normalised episode starts at sample 0.  Model step ``j`` fires at the first control
  step ``k`` with ``k * ts >= j * T_m``, i.e. ``k_j = ceil(j * T_m / ts)``, so it is never early and
  at most one control period late: ``0 <= k_j * ts - j * T_m < ts`` for every ``j``, for ever.
  With ``step_at_start=False`` the literal paper timing is used (``t = t_r = 0`` initially, so the
  first step fires once ``T_m`` has elapsed): step ``j`` fires at ``ceil((j + 1) * T_m / ts)``.
* **Output applied one model step later.**  The output of model step ``j`` becomes the command at
  model step ``j + 1`` (the model gets a whole period to compute).  :meth:`tick_event` returns a
  :class:`ModelStepEvent` whose ``apply_index`` says which output to apply at this tick (``None``
  at the first step) while ``index`` is the step whose input is sent now.  Between model steps the
  command is held.
* **Remainder carried exactly.**  The paper's pseudo-code writes ``t_r <- t - T_m``, dropping the
  previous remainder; we carry ``t_r <- t + t_r - T_m``, so the mean model period equals ``T_m``
  exactly over any horizon.  Internally the ratio ``T_m / ts`` is an exact rational ``p / q`` and
  the clock is an integer count of control steps, so there is no floating-point drift at all (the
  next firing step is ``ceil(m * p / q)`` in integer arithmetic).

* **Retimed by the tempo servo.**  :meth:`ModelStepScheduler.retime` changes ``T_m`` from the
  latest model step on (VFIL's tempo servo, :mod:`vfil.runtime.tempo`); the schedule continues
  from that step's ideal time.  Without a retime nothing here differs from a constant ``T_m``.

Where the paper's formula drifts
--------------------------------
With ``r = T_m / ts`` the paper's update makes each period ``a_{j+1} = ceil(2 r - a_j)`` control
steps, whose mean is ``ceil(r)`` when ``frac(r) > 1/2`` and ``floor(r) + 1/2`` when
``0 < frac(r) < 1/2``; it is exact only for integer or half-integer ``r``.  Of the paper's labels
only 1.4 Hz is affected: ``T_m = 0.6 / (1.4 * 25) = 17.142857 ms`` (``r = 60/7``), the paper's
formula steps every 9 control steps = 18 ms, i.e. the model runs 4.8 % slow (the robot would wipe at
about 1.333 Hz instead of 1.4 Hz) and after 1000 model steps it lags by 857 ms = 428 control
periods.  :class:`PaperSchedulerFormula` reproduces it for tests and documentation.

Float periods are converted to an exact ratio: if ``T_m / ts`` is within 1e-12 (relative) of a
rational with denominator <= 10 000 it is snapped to it (so ``0.6 / (1.4 * 25) / 0.002`` becomes
exactly ``60/7`` and ``0.04 / 0.002`` exactly ``20``); otherwise the exact binary value of the float
ratio is used.  Pass :class:`fractions.Fraction` periods to bypass the snapping.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from vfil.timebase import (
    BASE_FREQUENCY_HZ,
    CONTROL_PERIOD_S,
    MODEL_RATE_HZ,
    check_positive_finite,
    model_period_s,
)

__all__ = [
    "ModelStepEvent",
    "ModelStepScheduler",
    "PaperSchedulerFormula",
]

_SNAP_MAX_DENOMINATOR = 10_000
_SNAP_REL_TOL = 1e-12

Period = float | int | Fraction


@dataclass(frozen=True, slots=True)
class ModelStepEvent:
    """A model step firing at a control step: send input ``index``, apply output ``apply_index``."""

    index: int
    """Model step whose input (the robot's response) is sent now (0-based)."""
    control_step: int
    """Control step (0-based tick count) at which it fires."""
    time_s: float
    """Time of that control step, ``control_step * ts`` (s)."""
    ideal_time_s: float
    """Ideal (unquantised) time of this model step on the T_m grid (s)."""
    apply_index: int | None
    """Model step whose output becomes the command now (``index - 1``), None at the first step."""


def _as_fraction(value: Period) -> Fraction:
    """Exact rational value of a real number (floats by their exact binary value)."""
    if isinstance(value, numbers.Integral):
        return Fraction(int(value))
    if isinstance(value, Fraction):
        return value
    return Fraction(float(value))


def _exact_ratio(model_period: Period, control_period: Period) -> Fraction:
    """Ratio T_m/ts as an exact rational; float round-off is snapped to a small-denominator one."""
    exact = _as_fraction(model_period) / _as_fraction(control_period)
    if isinstance(model_period, numbers.Rational) and isinstance(control_period, numbers.Rational):
        return exact
    snapped = exact.limit_denominator(_SNAP_MAX_DENOMINATOR)
    if abs(snapped - exact) <= _SNAP_REL_TOL * exact:
        return snapped
    return exact


def _model_ratio(model_period_s: Period, control_period_s: float) -> Fraction:
    """T_m/ts as :func:`_exact_ratio` gives it, refused below 1 (T_m must be a period >= ts)."""
    check_positive_finite("model_period_s", model_period_s)
    ratio = _exact_ratio(model_period_s, control_period_s)
    if ratio < 1:
        raise ValueError(
            f"model_period_s ({float(model_period_s)!r} s) must be >= control_period_s "
            f"({float(control_period_s)!r} s): the model can step at most once per control step"
        )
    return ratio


class _SchedulerCounters:
    """What both schedulers report about their clock (their slots hold the values)."""

    __slots__ = ()
    _control_period_s: float
    _offset: int
    _steps: int
    _tick: int

    @property
    def control_period_s(self) -> float:
        """Control period ts (s)."""
        return self._control_period_s

    @property
    def step_at_start(self) -> bool:
        """Whether model step 0 fires at control step 0."""
        return self._offset == 0

    @property
    def control_steps(self) -> int:
        """Number of control steps (tick calls) so far."""
        return self._tick

    @property
    def steps_taken(self) -> int:
        """Number of model steps fired so far."""
        return self._steps

    @property
    def step_index(self) -> int:
        """Index of the current (latest fired) model step, -1 before the first."""
        return self._steps - 1


class ModelStepScheduler(_SchedulerCounters):
    """Drift-free Algorithm 2 scheduler: tick() once per control step, True when the model steps."""

    __slots__ = (
        "_anchor_m",
        "_anchor_n",
        "_control_period_s",
        "_initial",
        "_model_period_s",
        "_next_tick",
        "_offset",
        "_p",
        "_q",
        "_ratio",
        "_steps",
        "_tick",
    )

    def __init__(
        self,
        control_period_s: Period,
        model_period_s: Period,
        *,
        step_at_start: bool = True,
    ) -> None:
        """Schedule model steps of period model_period_s on a control_period_s clock (both s)."""
        ts = check_positive_finite("control_period_s", control_period_s)
        ratio = _model_ratio(model_period_s, control_period_s)
        self._control_period_s = ts
        self._initial = ratio
        self._set_ratio(ratio)
        # Step m (offset included) is due at control step ceil((anchor_n + (m - anchor_m) p) / q):
        # ceil(m p / q) until a retime moves the anchor to the step it follows.
        self._anchor_m = 0
        self._anchor_n = 0
        self._offset = 0 if step_at_start else 1
        self._tick = 0
        self._steps = 0
        self._next_tick = self.control_step_of(0)

    def _set_ratio(self, ratio: Fraction) -> None:
        self._ratio = ratio
        self._p = ratio.numerator
        self._q = ratio.denominator
        self._model_period_s = float(ratio) * self._control_period_s

    def _due(self, m: int) -> int:
        """Control step at which step m (offset included) is due: the ceiling of its ideal time."""
        return -((-(self._anchor_n + (m - self._anchor_m) * self._p)) // self._q)

    @classmethod
    def vfil(
        cls,
        f_label_hz: float,
        *,
        base_frequency_hz: float = BASE_FREQUENCY_HZ,
        model_rate_hz: float = MODEL_RATE_HZ,
        control_period_s: float = CONTROL_PERIOD_S,
        step_at_start: bool = True,
    ) -> ModelStepScheduler:
        """Scheduler for VFIL at commanded motion frequency ``f_label_hz`` (T_m = f0/(f F))."""
        period = model_period_s(f_label_hz, base_frequency_hz, model_rate_hz)
        return cls(control_period_s, period, step_at_start=step_at_start)

    @classmethod
    def cfil(
        cls,
        *,
        model_rate_hz: float = MODEL_RATE_HZ,
        control_period_s: float = CONTROL_PERIOD_S,
        step_at_start: bool = True,
    ) -> ModelStepScheduler:
        """Scheduler for CFIL: the model steps at the constant rate F (T_m = 1/F)."""
        period = model_period_s(None, model_rate_hz=model_rate_hz)
        return cls(control_period_s, period, step_at_start=step_at_start)

    def tick(self) -> bool:
        """Advance one control step; True when the model steps at this control step."""
        k = self._tick
        self._tick = k + 1
        if k != self._next_tick:
            return False
        m = self._steps + 1
        self._steps = m
        self._next_tick = self._due(m + self._offset)
        return True

    def tick_event(self) -> ModelStepEvent | None:
        """Advance one control step like :meth:`tick`; the firing model step's event, else None."""
        k = self._tick
        if not self.tick():
            return None
        j = self._steps - 1
        # (+ 0.0 before any retime: the same float as (j + offset) · T_m)
        anchor_s = self._anchor_n / self._q * self._control_period_s
        ideal_s = (j + self._offset - self._anchor_m) * self._model_period_s + anchor_s
        return ModelStepEvent(
            index=j,
            control_step=k,
            time_s=k * self._control_period_s,
            ideal_time_s=ideal_s,
            apply_index=j - 1 if j > 0 else None,
        )

    def reset(self) -> None:
        """Return to the start of a trial (no control or model steps taken, the first period)."""
        self._set_ratio(self._initial)
        self._anchor_m = 0
        self._anchor_n = 0
        self._tick = 0
        self._steps = 0
        self._next_tick = self.control_step_of(0)

    def retime(self, model_period_s: Period) -> None:
        """Change T_m from the latest model step on: the next step is due T_m (s) after its
        ideal time, and so on (the tempo servo's clock, :mod:`vfil.runtime.tempo`).

        The new ratio T_m/ts is rounded to a denominator of at most 10 000 and the latest step's
        ideal time to that denominator (less than 1e-4 control periods): the clock stays exact
        integer arithmetic between retimes. Afterwards :meth:`control_step_of`,
        :meth:`fires_at` and :meth:`schedule` describe the schedule from the latest step on.
        """
        # a ratio >= 1 stays >= 1: 1/1 is nearer to it than any fraction below 1
        ratio = _model_ratio(model_period_s, self._control_period_s).limit_denominator(
            _SNAP_MAX_DENOMINATOR
        )
        if ratio == self._ratio:
            return
        if self._steps == 0:  # nothing fired yet: the whole schedule takes the new period
            self._set_ratio(ratio)
            self._next_tick = self.control_step_of(0)
            return
        m = self._steps - 1 + self._offset  # the latest step, whose ideal time anchors the rest
        ideal = Fraction(self._anchor_n + (m - self._anchor_m) * self._p, self._q)
        self._set_ratio(ratio)
        self._anchor_m = m
        self._anchor_n = round(ideal * self._q)
        self._next_tick = self._due(m + 1)

    def control_step_of(self, index: int) -> int:
        """Control step (0-based) at which model step ``index`` fires: ceil((index + offset) r)
        (after a :meth:`retime`, for the steps from the latest retime on)."""
        if index < 0:
            raise ValueError(f"model step index must be >= 0, got {index}")
        m = int(index) + self._offset
        if m < self._anchor_m:
            raise ValueError(
                f"model step {index} came before the latest retime (step "
                f"{self._anchor_m - self._offset}): its control step is no longer kept"
            )
        return self._due(m)

    def fires_at(self, control_step: int) -> bool:
        """Whether a model step fires at control step ``control_step`` (0-based); does not tick."""
        if control_step < 0:
            return False
        # largest m with ideal(m) <= control_step
        m = self._anchor_m + (int(control_step) * self._q - self._anchor_n) // self._p
        return m >= max(self._offset, self._anchor_m) and self._due(m) == control_step

    def schedule(self, n_control_steps: int) -> np.ndarray:
        """Control steps at which the model fires among the first n control steps (after a
        :meth:`retime`, those from the latest retime on)."""
        if n_control_steps < 0:
            raise ValueError(f"n_control_steps must be >= 0, got {n_control_steps}")
        p, q, a, n0 = self._p, self._q, self._anchor_m, self._anchor_n
        first = max(self._offset, a)
        # ideal(m) <= n - 1  <=>  n0 + (m - a) p <= (n - 1) q
        m_max = a + ((n_control_steps - 1) * q - n0) // p if n_control_steps > 0 else first - 1
        ticks = [self._due(m) for m in range(first, m_max + 1)]
        return np.asarray(ticks, dtype=np.int64)

    @property
    def model_period_s(self) -> float:
        """Effective model period T_m (s), after snapping the ratio to an exact rational."""
        return self._model_period_s

    @property
    def control_steps_per_model_step(self) -> Fraction:
        """Exact ratio T_m/ts used internally (the mean number of control steps per model step)."""
        return self._ratio

    @property
    def next_step_control_step(self) -> int:
        """Control step (0-based) at which the next model step will fire."""
        return self._next_tick

    @property
    def control_steps_until_next_step(self) -> int:
        """Ticks until the next model step: 0 means the next :meth:`tick` fires."""
        return self._next_tick - self._tick

    @property
    def remainder_s(self) -> float:
        """Carried remainder t_r after the latest model step (s), in [0, ts); 0 before the first."""
        if self._steps == 0:
            return 0.0
        m = self._steps - 1 + self._offset
        k = self._due(m)
        ideal = self._anchor_n + (m - self._anchor_m) * self._p
        return float(Fraction(k * self._q - ideal, self._q)) * self._control_period_s

    @property
    def time_since_step_s(self) -> float:
        """Time t since the latest model step, as Algorithm 2 counts it at the next check (s)."""
        if self._steps == 0:
            return self._tick * self._control_period_s
        last = self.control_step_of(self._steps - 1)
        return (self._tick - last) * self._control_period_s

    def __repr__(self) -> str:
        """Short description with periods and progress."""
        return (
            f"{type(self).__name__}(control_period_s={self._control_period_s!r}, "
            f"model_period_s={self._model_period_s!r}, step_at_start={self.step_at_start}, "
            f"control_steps={self._tick}, steps_taken={self._steps})"
        )


class PaperSchedulerFormula(_SchedulerCounters):
    """The paper's literal pseudo-code (``t_r <- t - T_m``, float clock); drifts: tests, docs."""

    __slots__ = ("_control_period_s", "_model_period_s", "_offset", "_steps", "_t", "_tick", "_tr")

    def __init__(
        self,
        control_period_s: Period,
        model_period_s: Period,
        *,
        step_at_start: bool = True,
    ) -> None:
        """Same arguments as :class:`ModelStepScheduler`."""
        ts = check_positive_finite("control_period_s", control_period_s)
        tm = check_positive_finite("model_period_s", model_period_s)
        if tm < ts:
            raise ValueError(f"model_period_s ({tm!r} s) must be >= control_period_s ({ts!r} s)")
        self._control_period_s = ts
        self._model_period_s = tm
        self._offset = 0 if step_at_start else 1
        self.reset()

    def reset(self) -> None:
        """Return to the start of a trial (t = t_r = 0)."""
        self._tick = 0
        self._steps = 0
        self._t = 0.0
        self._tr = 0.0

    def tick(self) -> bool:
        """Advance one control step with the paper's update; True when the model steps."""
        if self._tick == 0 and self._offset == 0:
            stepped = True  # forced step 0 at the start; t and t_r stay 0
        else:
            stepped = self._t + self._tr >= self._model_period_s
            if stepped:
                self._tr = self._t - self._model_period_s  # the paper drops the old t_r here
                self._t = 0.0
        if stepped:
            self._steps += 1
        self._t += self._control_period_s
        self._tick += 1
        return stepped

    def tick_event(self) -> ModelStepEvent | None:
        """Advance one control step like :meth:`tick`; the firing model step's event, else None."""
        k = self._tick
        if not self.tick():
            return None
        j = self._steps - 1
        return ModelStepEvent(
            index=j,
            control_step=k,
            time_s=k * self._control_period_s,
            ideal_time_s=(j + self._offset) * self._model_period_s,
            apply_index=j - 1 if j > 0 else None,
        )

    @property
    def model_period_s(self) -> float:
        """Nominal model period T_m (s)."""
        return self._model_period_s

    @property
    def remainder_s(self) -> float:
        """The paper's carried remainder t_r (s); can go negative, which is how it drifts."""
        return self._tr
