"""How Algorithm 2 turns model outputs into a 500 Hz command: interpolation and lead.

The model steps every ``model_period`` T_m (17–120 ms); the follower's 4-channel law wants a
reference every control period ts = 2 ms. Model output j (input: the follower at model step j)
predicts the leader at model step j + 1. Three ways to fill the control steps in between, with
P_j the predicted leader (θ, τ) of output j and k_j the control step of model step j:

* ``hold`` — the paper: P_j is the command from k_{j+1} to k_{j+2}, with the predicted ω × f/f0.
  The command is on average T_m/2 behind the time P_j predicts (20 ms at 0.6 Hz, 60 ms at 0.2 Hz);
  the model gets a whole model period to compute.
* ``ramp`` — a first-order hold on the predictions: from P_{j−1} at k_j linearly to P_j at k_{j+1},
  which it reaches exactly (the same value at the same control step as ``hold`` applies it), so
  the command is on time. P_j is needed from k_j + 1 on: the model gets one control period to
  compute (the paper-size step takes ≈ 0.2–0.4 ms; a threaded model that is not done by then is
  waited for and counted late).
* ``predictive`` — keeps the paper's whole period to compute: from k_{j+1} to k_{j+2} it ramps
  from E_{j−1} to E_j = P_j + T_m·ω̂_j (θ extrapolated one model period along the predicted
  velocity ω̂_j × f/f0; τ as predicted), so θ is on time for motion at constant velocity and
  continuous at every model step.

Velocity reference (``velocity_reference``). ``model`` (default): the predicted leader ω
(normalized time × f/f0) interpolated over the same segment as θ, so that position and
velocity refer to the same instant of the predicted trajectory. ``slope``: Δθ over the segment,
the exact derivative of the commanded θ (with ``predictive``, E_j = 2P_j − P_{j−1} for θ and
τ). ``slope`` differentiates the step-to-step jitter of the predictions; on the baseline
checkpoints its velocity kicks broke every closed-loop trial (docs/runtime.md). τ is
interpolated like θ.

A lead (s) extrapolates the command along its velocity reference, θ + lead · ω: it compensates
the follower's own tracking lag behind its reference, measured per label by replaying a known
leader (:mod:`vfil.runtime.latency`), never tuned on closed-loop success. With ``adapt_lead``
= P > 0 the lead then follows the trial itself: each model step it moves by a fraction of how far
the follower trails the model's own prediction of it along its velocity (an integrator over about
P motion periods of normalized time; :func:`vfil.runtime.leaders.follower_lag_s`).

Tempo servo (``tempo_gain``; VFIL only, 0 = off). The clock itself follows the stroke periods
the follower achieves (:mod:`vfil.runtime.tempo`).

Offset guard (``offset_guard`` K; 0 = off). After the interpolation and lead, the commanded θ is
kept within K × the largest leader–follower offset of the demonstrations of the follower's
measured θ, joint by joint (ω and τ stay the model's): a model that commands a pose inside the
board, which no leader of the demonstrations did, presses the follower into it and stalls.
``guard_scaling`` ``slow`` (the default) shrinks VFIL's bound × f / f_slowest below the slowest
demonstrated label, where its motion runs slower than any leader's did. ``guard_release_s`` T
(VFIL below the slowest demonstrated label only; 0 = off) lets the bound of a joint commanded
beyond it for most of the last T seconds give way: a stall, the command pushing on at the end
of a stroke the follower has turned at.

Both are on by default in an evaluation (K = 1, gain 0.5; chosen at the training labels,
docs/runtime.md); :class:`~vfil.runtime.leaders.ModelLeader` alone has neither unless asked.

Label input (``label_input``). ``commanded`` (the paper): the model's label input is the
commanded frequency f. ``clamped``: it is f clipped to the range of labels the model was trained
on (0.4–0.8 Hz for the paper's data); the scheduler, the velocity scaling f0/f and the lead
still use f. An unseen label is 2.5–5 scaler σ outside the training range at 0.2 and 1.4 Hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from vfil.channels import N_JOINTS
from vfil.runtime.tempo import (
    DEFAULT_TEMPO_HYSTERESIS_RAD,
    DEFAULT_TEMPO_JOINT,
    DEFAULT_TEMPO_LIMIT,
)

Interpolation = Literal["hold", "ramp", "predictive"]
INTERPOLATIONS: tuple[str, ...] = ("hold", "ramp", "predictive")
#: Chosen on training labels and trial seeds disjoint from the evaluation's (docs/runtime.md).
DEFAULT_INTERPOLATION: Interpolation = "ramp"
VelocityReference = Literal["model", "slope"]
VELOCITY_REFERENCES: tuple[str, ...] = ("model", "slope")
DEFAULT_VELOCITY_REFERENCE: VelocityReference = "model"
MEASURED = "measured"
LabelInput = Literal["commanded", "clamped"]
LABEL_INPUTS: tuple[str, ...] = ("commanded", "clamped")
DEFAULT_LABEL_INPUT: LabelInput = "commanded"
#: Chosen on training labels and trial seeds disjoint from the evaluation's (docs/runtime.md):
#: the command's angles stay within the largest leader–follower offset of the demonstrations.
DEFAULT_OFFSET_GUARD = 1.0
#: VFIL's tempo servo gain, chosen likewise (0 = the paper's clock at f).
DEFAULT_TEMPO_GAIN = 0.5
GuardScaling = Literal["fixed", "speed", "slow"]
GUARD_SCALINGS: tuple[str, ...] = ("fixed", "speed", "slow")
#: ``fixed``: the demonstrations' offsets at every label. ``speed``: VFIL's bound grows with
#: its commanded speed beyond the fastest demonstration (× max(1, f / f_fastest)). ``slow``:
#: VFIL's bound shrinks with its commanded speed below the slowest demonstration
#: (× min(1, f / f_slowest)); chosen by a probe far below the labels (docs/runtime.md).
DEFAULT_GUARD_SCALING: GuardScaling = "slow"
#: VFIL's guard release time constant (s; 0 = off), below the slowest demonstrated label; chosen
#: by two probes far below and beyond the labels (docs/runtime.md, "The guard's release").
DEFAULT_GUARD_RELEASE_S = 1.0
GuardReleaseScope = Literal["slow", "approach"]
GUARD_RELEASE_SCOPES: tuple[str, ...] = ("slow", "approach")
#: ``slow``: the release acts below the slowest demonstrated label only. ``approach``: there,
#: and at every other label until the stroke starts (the tempo servo's first turning point).
DEFAULT_GUARD_RELEASE_SCOPE: GuardReleaseScope = "slow"
#: Runtime settings newer than some recorded runs, as those runs ran before the settings existed
#: (for reading or resuming an older ``settings.json``).
RUNTIME_BEFORE_THE_SETTING: dict[str, object] = {
    "guard_scaling": "fixed",
    "guard_release_s": 0.0,
    "guard_release_scope": "slow",
}


@dataclass(frozen=True)
class RuntimeConfig:
    """Delivery of model outputs: interpolation between model steps and the command lead.

    ``lead`` is ``"measured"`` (the follower's tracking lag at the trial's label, measured by
    replaying a known leader on the trial's rig, cached; negative if the follower runs ahead)
    or a fixed lead in s (0 = none, negative delays the command). ``label_input`` is
    ``"commanded"`` or ``"clamped"`` (to the checkpoint's training labels). ``adapt_lead``
    (motion periods; 0 = off) starts from that lead and adjusts it during each trial by the
    follower's lag behind the model's prediction of it. ``tempo_gain`` (0 = off, else in
    (0, 1]) runs VFIL's tempo servo on joint ``tempo_joint`` with a Schmitt band of
    ``tempo_hysteresis_rad`` (rad); CFIL's clock is constant and ignores it.
    """

    interpolation: str = DEFAULT_INTERPOLATION
    lead: float | str = MEASURED
    velocity_reference: str = DEFAULT_VELOCITY_REFERENCE
    label_input: str = DEFAULT_LABEL_INPUT
    adapt_lead: float = 0.0
    tempo_gain: float = DEFAULT_TEMPO_GAIN
    tempo_joint: int = DEFAULT_TEMPO_JOINT
    tempo_hysteresis_rad: float = DEFAULT_TEMPO_HYSTERESIS_RAD
    tempo_limit: float = DEFAULT_TEMPO_LIMIT
    """The servo's clock gain stays within [1/limit, limit] (> 1)."""
    tempo_first_gain: float = 0.0
    """0: the servo's first period moves the clock by ``tempo_gain`` like every other. In
    (0, 1]: its gain on the first period it accepts."""
    offset_guard: float = DEFAULT_OFFSET_GUARD
    """0: off. k > 0: the commanded θ stays within k × the largest leader–follower offset of
    the demonstrations, per joint, of the follower's measured θ (default 1: the offsets the
    demonstrations had, no more)."""
    guard_scaling: str = DEFAULT_GUARD_SCALING
    """``fixed``: the bound is the same at every label. ``speed`` (VFIL only: its motion runs
    f / f_d faster than demonstration d): × max(1, f / f_fastest), f_fastest the fastest
    demonstration's label, so a command beyond the demonstrated speeds may lead its follower
    as far as a proportionally faster leader would."""
    guard_release_s: float = DEFAULT_GUARD_RELEASE_S
    """0: the guard's bound holds. T > 0 (s; VFIL below the slowest demonstrated label only,
    :func:`vfil.eval.protocol.guard_release`): a joint whose command was beyond the guard's
    full bound for more than half of about the last T seconds gets a narrower bound, down to
    10 % (:func:`vfil.runtime.kernels.offset_guard_release`). No effect with the guard off."""
    guard_release_scope: str = DEFAULT_GUARD_RELEASE_SCOPE
    """``slow``: the release below the slowest demonstrated label only. ``approach``: at every
    other label too, until the stroke starts (the tempo servo's first turning point)."""

    def __post_init__(self) -> None:
        self._check_choice("interpolation", INTERPOLATIONS)
        self._check_choice("velocity_reference", VELOCITY_REFERENCES)
        self._check_choice("label_input", LABEL_INPUTS)
        self._check_off_or_positive("adapt_lead", "a number of motion periods > 0")
        if not (_is_real(self.tempo_gain) and (self.tempo_gain == 0 or 0 < self.tempo_gain <= 1)):
            raise ValueError(
                f"RuntimeConfig.tempo_gain={self.tempo_gain!r}: expected 0 (off) or a gain in "
                "(0, 1]"
            )
        if isinstance(self.tempo_joint, bool) or not isinstance(self.tempo_joint, int):
            raise ValueError(
                f"RuntimeConfig.tempo_joint={self.tempo_joint!r}: expected a joint index"
            )
        if not (0 <= self.tempo_joint < N_JOINTS):
            raise ValueError(
                f"RuntimeConfig.tempo_joint={self.tempo_joint!r}: expected 0..{N_JOINTS - 1}"
            )
        if not (
            _is_real(self.tempo_hysteresis_rad)
            and self.tempo_hysteresis_rad > 0
            and math.isfinite(self.tempo_hysteresis_rad)
        ):
            raise ValueError(
                f"RuntimeConfig.tempo_hysteresis_rad={self.tempo_hysteresis_rad!r}: expected a "
                "band > 0 (rad)"
            )
        if not (
            _is_real(self.tempo_limit) and self.tempo_limit > 1 and math.isfinite(self.tempo_limit)
        ):
            raise ValueError(
                f"RuntimeConfig.tempo_limit={self.tempo_limit!r}: expected a finite bound > 1"
            )
        if not (
            _is_real(self.tempo_first_gain)
            and (self.tempo_first_gain == 0 or 0 < self.tempo_first_gain <= 1)
        ):
            raise ValueError(
                f"RuntimeConfig.tempo_first_gain={self.tempo_first_gain!r}: expected 0 (the "
                "servo's gain) or a gain in (0, 1]"
            )
        self._check_choice("guard_scaling", GUARD_SCALINGS)
        self._check_off_or_positive("offset_guard", "a factor > 0")
        self._check_off_or_positive("guard_release_s", "a time constant > 0 (s)")
        self._check_choice("guard_release_scope", GUARD_RELEASE_SCOPES)
        if isinstance(self.lead, str):
            if self.lead != MEASURED:
                raise ValueError(
                    f"RuntimeConfig.lead={self.lead!r}: expected {MEASURED!r} or a lead in s"
                )
        elif isinstance(self.lead, bool) or not (
            isinstance(self.lead, (int, float)) and math.isfinite(self.lead)
        ):
            raise ValueError(
                f"RuntimeConfig.lead={self.lead!r}: expected {MEASURED!r} or a finite lead in s"
            )

    def _check_choice(self, name: str, allowed: tuple[str, ...]) -> None:
        """Refuses a field that is none of ``allowed``."""
        value = getattr(self, name)
        if value not in allowed:
            raise ValueError(
                f"RuntimeConfig.{name}={value!r}: expected one of {', '.join(allowed)}"
            )

    def _check_off_or_positive(self, name: str, positive: str) -> None:
        """Refuses a field that is not 0 (off) or a finite real number > 0 (not a bool)."""
        value = getattr(self, name)
        if not (_is_real(value) and value >= 0 and math.isfinite(value)):
            raise ValueError(f"RuntimeConfig.{name}={value!r}: expected 0 (off) or {positive}")

    @property
    def measured_lead(self) -> bool:
        """Whether the lead is measured per label rather than fixed."""
        return self.lead == MEASURED

    def to_dict(self) -> dict[str, object]:
        """JSON-able settings."""
        return {
            "interpolation": self.interpolation,
            "lead": self.lead,
            "velocity_reference": self.velocity_reference,
            "label_input": self.label_input,
            "adapt_lead": self.adapt_lead,
            "tempo_gain": self.tempo_gain,
            "tempo_joint": self.tempo_joint,
            "tempo_hysteresis_rad": self.tempo_hysteresis_rad,
            "tempo_limit": self.tempo_limit,
            "tempo_first_gain": self.tempo_first_gain,
            "offset_guard": self.offset_guard,
            "guard_scaling": self.guard_scaling,
            "guard_release_s": self.guard_release_s,
            "guard_release_scope": self.guard_release_scope,
        }


def _is_real(value: object) -> bool:
    """A real number that is not a bool (bools are ints to Python)."""
    return not isinstance(value, bool) and isinstance(value, (int, float))


def parse_lead(text: str) -> float | str:
    """A ``--lead`` value: ``measured``, ``none`` (0 s), or a lead in s (``0.005``, ``5ms``)."""
    value = text.strip().lower()
    if value == MEASURED:
        return MEASURED
    if value == "none":
        return 0.0
    scale = 1.0
    if value.endswith("ms"):
        value, scale = value[:-2], 1e-3
    elif value.endswith("s"):
        value = value[:-1]
    try:
        lead = float(value) * scale
    except ValueError:
        raise ValueError(
            f"--lead {text!r}: expected 'measured', 'none' or a lead such as 5ms"
        ) from None
    RuntimeConfig(lead=lead)  # validates
    return lead
