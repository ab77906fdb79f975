"""The paper's protocol on real arms: trials on a follower that is not simulated.

The same plan (:class:`~vfil.eval.protocol.EvaluationPlan`), the same leaders
(:func:`~vfil.eval.protocol.make_leader`: the model through Algorithm 2, or playback) and the
same loop (:class:`~vfil.runtime.loop.AutonomousLoop`) as ``vfil evaluate`` on the simulator,
run one trial after another on one connected follower, paced by the clock the caller gives (a
wall clock on hardware, with the model on its own thread). What differs is what a real rig can
know. There is no ground truth: success is the experimenter's verdict (``judge``: kept the
eraser on the board and wiped, asked after each trial; None when nobody judges, as on an
emulated bus); the achieved frequency is measured from the follower's encoders, by forward
kinematics of the hand along the wiping axis over the trial from ``measure_from_s``. Each
trial starts by bringing the follower to the trials' start pose
(:class:`~vfil.runtime.leaders.PoseLeader`). A measured lead is measured on the arm itself, by
replaying the dataset's f0 demonstration time-scaled to the label
(:func:`~vfil.eval.latency.replay_tracking_lag`), once per (height, label) and session.

``results.json`` is rewritten atomically after every trial, so an interrupted session keeps
every finished trial and ``resume`` runs only the others; ``table.md`` gives each cell's
judged successes with a Wilson interval and the mean achieved frequency.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

import vfil
from vfil.atomic import write_json_atomically, write_text_atomically
from vfil.control.joint import JointState
from vfil.eval.latency import LagMeasurement, nearest_demonstrated_height, replay_tracking_lag
from vfil.eval.playback import playback_demonstration
from vfil.eval.protocol import EvaluationPlan, Sources, make_leader
from vfil.eval.statistics import wilson_interval
from vfil.eval.trial import TrialSpec
from vfil.rig import ControlConfig, Rig
from vfil.robot.clock import Clock, WallClock
from vfil.robot.interface import ArmPair
from vfil.runtime.interpolation import RUNTIME_BEFORE_THE_SETTING
from vfil.runtime.leaders import LeaderSource, PoseLeader
from vfil.runtime.loop import AutonomousLoop, LoopStats
from vfil.tasks.measures import stroke_amplitude, wiping_frequency
from vfil.tasks.wiping import START_POSE_RAD, WIPING_AXIS, follower_hand_positions

__all__ = [
    "ArmsSession",
    "ArmsTrialResult",
    "Judge",
    "arms_table",
    "evaluate_on_arms",
    "run_trial_on_arms",
]

Judge = Callable[[TrialSpec, "ArmsTrialResult"], bool | None]
"""The experimenter's verdict on a finished trial: success, failure, or None (not judged)."""


@dataclass(frozen=True)
class ArmsSession:
    """How trials run on arms: length (s), the start-pose move (s), where the frequency is
    measured from (s), the controller, the lead measurement."""

    duration_s: float = 40.0
    to_start_s: float = 3.0
    measure_from_s: float = 15.0
    control: ControlConfig = field(default_factory=ControlConfig)
    lag: LagMeasurement = field(default_factory=LagMeasurement)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s={self.duration_s!r}: must be > 0 s")
        if not (math.isfinite(self.to_start_s) and self.to_start_s > 0):
            raise ValueError(f"to_start_s={self.to_start_s!r}: must be > 0 s")
        if not (0 <= self.measure_from_s < self.duration_s):
            raise ValueError(
                f"measure_from_s={self.measure_from_s!r}: must lie in [0, {self.duration_s}) s"
            )


@dataclass(frozen=True)
class ArmsTrialResult:
    """One record of results.json for a trial on arms."""

    method: str
    height_cm: float
    f_label: float
    trial: int
    success: bool | None
    """The experimenter's verdict; None when not judged."""
    achieved_frequency_hz: float | None
    """From the follower's encoders (forward kinematics, wiping axis), None below a cycle."""
    stroke_amplitude_m: float | None
    frequency_error_percent: float | None
    control_steps: int
    model_steps: int
    overruns: int
    lead_s: float
    failure: str | None
    wall_time_s: float
    supervisor: dict[str, object] | None = None

    @property
    def name(self) -> str:
        """The trial's name, as :attr:`TrialSpec.name`."""
        return f"{self.method}_h{self.height_cm:g}_f{self.f_label:g}_t{self.trial}"

    def to_dict(self) -> dict[str, object]:
        """JSON-able record."""
        return asdict(self)


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _move_to(
    rig: Rig, pose_rad: np.ndarray, session: ArmsSession, clock: Clock | None
) -> LoopStats:
    """Brings ``rig``'s follower to ``pose_rad`` (rad) along ``session.to_start_s`` of
    minimum-jerk path (:class:`~vfil.runtime.leaders.PoseLeader`)."""
    period = rig.pair.control_period_s
    to_pose = PoseLeader(np.asarray(pose_rad, dtype=float), session.to_start_s, period)
    return AutonomousLoop(rig.pair, rig.follower_controller(), to_pose).run(
        round(session.to_start_s / period), clock=clock, realtime=isinstance(clock, WallClock)
    )


def run_trial_on_arms(
    pair: ArmPair,
    leader: LeaderSource,
    spec: TrialSpec,
    session: ArmsSession,
    clock: Clock | None = None,
    lead_s: float = 0.0,
) -> ArmsTrialResult:
    """Brings the follower to the start pose, runs one trial with ``leader`` and measures it;
    returns the record (not judged yet)."""
    rig = Rig(pair, session.control)
    period = pair.control_period_s
    moved = _move_to(rig, np.array(START_POSE_RAD), session, clock)
    n = round(session.duration_s / period)
    theta = np.full((n, len(START_POSE_RAD)), np.nan)
    stats: LoopStats = moved
    started = time.perf_counter()
    if moved.failure is None:

        def record(k: int, state: JointState, command: JointState) -> None:
            theta[k] = state.theta

        # a fresh controller (observers) from the start pose; late model results are overruns
        stats = AutonomousLoop(pair, rig.follower_controller(), leader).run(
            n, on_step=record, clock=clock, realtime=isinstance(clock, WallClock)
        )
    wall = time.perf_counter() - started
    first = round(session.measure_from_s / period)
    measured = theta[first : stats.control_steps if moved.failure is None else 0]
    frequency = amplitude = math.nan
    if len(measured) > 1:
        hand = follower_hand_positions(measured)[:, WIPING_AXIS]
        frequency = wiping_frequency(hand, 1.0 / period)
        amplitude = stroke_amplitude(hand, 1.0 / period)
    failure = stats.failure if moved.failure is None else f"moving to the start: {moved.failure}"
    return ArmsTrialResult(
        method=spec.method,
        height_cm=round(spec.height_m * 100, 6),
        f_label=spec.f_label_hz,
        trial=spec.trial,
        success=None,
        achieved_frequency_hz=_finite_or_none(frequency),
        stroke_amplitude_m=_finite_or_none(amplitude),
        frequency_error_percent=_finite_or_none(100 * (frequency / spec.f_label_hz - 1)),
        control_steps=stats.control_steps,
        model_steps=len(getattr(leader, "model_step_control_steps", [])),
        overruns=stats.overruns,
        lead_s=lead_s,
        failure=failure,
        wall_time_s=round(wall, 3),
        supervisor=None if stats.supervisor is None else stats.supervisor.to_dict(period),  # type: ignore[arg-type]
    )


def _measure_leads_on_arms(
    pair: ArmPair,
    specs: list[TrialSpec],
    sources: Sources,
    session: ArmsSession,
    clock: Clock | None,
    known: dict[str, float],
    log: Callable[[str], None],
) -> Sources:
    """``sources`` with the lead of each model trial's (height, label) measured on the arm."""
    if not sources.runtime.measured_lead:
        return sources
    if sources.dataset is None:
        raise ValueError(
            "the measured lead replays a demonstration: give --data DIR, or --lead none"
        )
    f0 = sources.playback_base_frequency_hz
    leads = list(sources.leads_s)
    for h, f in sorted({(s.height_m, s.f_label_hz) for s in specs if s.method != "playback"}):
        key = f"h{h * 100:g}_f{f:g}"
        if key not in known:
            demo_height = nearest_demonstrated_height(sources.dataset, h, f0)
            demo, loop = playback_demonstration(sources.dataset, demo_height, f0)
            rig = Rig(pair, session.control)
            _move_to(rig, demo.follower_theta[0], session, clock)
            replay = replay_tracking_lag(rig, demo, loop, f, f0, session.lag, clock)
            known[key] = replay.lag_s if replay.failure is None else 0.0
            why = "" if replay.failure is None else f" (replay stopped: {replay.failure}; no lead)"
            log(f"tracking lag at {f:g} Hz, {h * 100:g} cm: {known[key] * 1e3:.1f} ms{why}")
        leads.append((h, f, known[key]))
    return replace(sources, leads_s=tuple(leads))


def evaluate_on_arms(
    out: Path,
    pair: ArmPair,
    plan: EvaluationPlan,
    sources: Sources,
    session: ArmsSession | None = None,
    *,
    clock_factory: Callable[[float], Clock] | None = None,
    judge: Judge | None = None,
    before_trial: Callable[[TrialSpec], None] | None = None,
    resume: bool = False,
    log: Callable[[str], None] = print,
) -> list[ArmsTrialResult]:
    """Runs every planned trial on the connected ``pair``'s follower, one after another, and
    writes OUT/results.json (after each trial), OUT/settings.json and OUT/table.md.

    ``clock_factory(period_s)`` makes each run's clock (a wall clock on hardware; None: the
    loop's simulated clock, for an emulated bus); ``before_trial(spec)`` is where the
    experimenter places the board and the eraser; ``judge`` gives each trial's verdict.
    """
    session = session or ArmsSession()
    sources.check(plan.methods)
    specs = plan.specs()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "results.json"
    done: dict[str, ArmsTrialResult] = {}
    known_leads: dict[str, float] = {}
    if resume and path.is_file():
        recorded = json.loads((out / "settings.json").read_text())
        if recorded.get("plan") != json.loads(json.dumps(asdict(plan))):
            raise ValueError(f"{out}: --resume needs the plan of the session it continues")
        # A setting the session's runtime did not have yet ran as it was then.
        runtime = {**RUNTIME_BEFORE_THE_SETTING, **recorded.get("runtime", {})}
        now = json.loads(json.dumps(asdict(sources.runtime)))
        if runtime != now:
            differ = sorted(k for k in set(runtime) | set(now) if runtime.get(k) != now.get(k))
            raise ValueError(
                f"{out}: --resume needs the runtime of the session it continues (it differs in "
                f"{', '.join(differ)}); give the same options, or another --out"
            )
        payload = json.loads(path.read_text())
        for record in payload["trials"]:
            result = ArmsTrialResult(**record)
            done[result.name] = result
        known_leads = dict(payload.get("leads_s", {}))
    elif path.exists():
        raise ValueError(
            f"{out} holds trials of an earlier session (results.json): pass --resume to keep "
            "them and run the others, or give another --out"
        )
    period = pair.control_period_s

    def clock() -> Clock | None:
        return None if clock_factory is None else clock_factory(period)

    settings = {
        "vfil_version": vfil.__version__,
        "robot": type(pair).__name__,
        "plan": asdict(plan),
        "session": asdict(session),
        "runtime": asdict(sources.runtime),
        "threaded_model": sources.threaded_model,
        "checkpoints": {
            "vfil": None if sources.vfil_checkpoint is None else str(sources.vfil_checkpoint),
            "cfil": None if sources.cfil_checkpoint is None else str(sources.cfil_checkpoint),
        },
        "dataset": None if sources.dataset is None else str(sources.dataset),
        "judged_by": "experimenter" if judge is not None else "nobody (success not recorded)",
    }
    write_json_atomically(out / "settings.json", settings)
    results: list[ArmsTrialResult] = [done[s.name] for s in specs if s.name in done]
    todo = [s for s in specs if s.name not in done]
    sources = _measure_leads_on_arms(pair, todo, sources, session, clock(), known_leads, log)

    def save() -> None:
        write_json_atomically(
            path, {"trials": [r.to_dict() for r in results], "leads_s": known_leads}
        )

    for count, spec in enumerate(todo, start=1):
        if before_trial is not None:
            before_trial(spec)
        leader = make_leader(spec, sources, period)
        lead = (
            0.0
            if spec.method == "playback"
            else float(sources.lead_for(spec.height_m, spec.f_label_hz) or 0.0)
        )
        try:
            result = run_trial_on_arms(pair, leader, spec, session, clock(), lead)
        finally:
            leader.close()
        if judge is not None:
            result = replace(result, success=judge(spec, result))
        results.append(result)
        save()
        stopped = result.failure is not None and any(
            word in result.failure for word in ("SafetyStop", "BusError")
        )
        log(
            f"[{count}/{len(todo)}] {spec.name}: "
            + (
                "not judged"
                if result.success is None
                else ("success" if result.success else "failure")
            )
            + f", {result.achieved_frequency_hz or float('nan'):.3f} Hz, "
            f"{result.overruns} overruns" + (f", {result.failure}" if result.failure else "")
        )
        if stopped:  # the arm's own safety acted: torque is off, a person must look
            raise RuntimeError(
                f"the session stopped after {spec.name}: {result.failure}; the finished trials "
                f"are in {path} (--resume continues)"
            )
        if result.failure is not None:
            pair.follower.release_hold()  # the loop left it holding; the next trial moves it
    save()
    order = {s.name: i for i, s in enumerate(specs)}
    results.sort(key=lambda r: order.get(r.name, len(order)))
    write_text_atomically(out / "table.md", arms_table(results))
    return results


def arms_table(results: list[ArmsTrialResult]) -> str:
    """Markdown: per method, height and label, judged successes (Wilson 95 %), the mean
    achieved frequency and its error, overruns."""
    lines = [
        "| method | height cm | label Hz | success (judged) | 95 % interval | achieved Hz | "
        "error % | overruns |",
        "|---|---|---|---|---|---|---|---|",
    ]
    cells: dict[tuple[str, float, float], list[ArmsTrialResult]] = {}
    for r in results:
        cells.setdefault((r.method, r.height_cm, r.f_label), []).append(r)
    for (method, height, label), rows in cells.items():
        judged = [r for r in rows if r.success is not None]
        ok = sum(bool(r.success) for r in judged)
        lo, hi = wilson_interval(ok, len(judged))
        freqs = [r.achieved_frequency_hz for r in rows if r.achieved_frequency_hz is not None]
        mean = float(np.mean(freqs)) if freqs else math.nan
        interval = f"{lo * 100:.0f}–{hi * 100:.0f} %" if judged else "-"
        lines.append(
            f"| {method} | {height:g} | {label:g} | {ok}/{len(judged)} of {len(rows)} | "
            f"{interval} | {mean:.3f} | {100 * (mean / label - 1):+.1f} | "
            f"{sum(r.overruns for r in rows)} |"
        )
    lines.append("")
    lines.append(
        "Success is the experimenter's verdict (a trial not judged counts in neither); the "
        "achieved frequency is measured from the follower's encoders by forward kinematics."
    )
    return "\n".join(lines) + "\n"
