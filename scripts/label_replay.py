"""One protocol trial again, with the model's label input set to other values (the clock, the
ω scaling and the lead stay the commanded label's): what the label input does to the motion.

usage: python scripts/label_replay.py EVAL_DIR TRIAL [LABEL ...] [--set FIELD=VALUE ...]
EVAL_DIR is one evaluation (its settings.json names the checkpoints, the data and the measured
leads), TRIAL a trial's name such as vfil_h10_f1.4_t1. Without LABEL, the commanded label only.
Each --set replaces one field of the recorded RuntimeConfig in every run but the first (e.g.
--set tempo_gain=0 for the paper's clock, --set offset_guard=0.5); values are read as JSON,
else as text.
Prints per run: the achieved frequency, the reason, the follower's peak servo torque as a
fraction of its limit and the spread (std, rad) of commanded and measured angles of j1 and j6
over the second half of the trial; with the offset guard on, the longest half stroke of the base
yaw (or the stretch after its last turning point) and how much of it the guard held the base
yaw's command at its full bound: a stall. The first run must reproduce the record in
results.json: settings newer than the evaluation are taken as it ran without them
(vfil.runtime.interpolation.RUNTIME_BEFORE_THE_SETTING).
"""

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from vfil.eval.protocol import EvaluationPlan, Sources, make_leader
from vfil.eval.trial import TrialConfig, run_trial
from vfil.runtime.interpolation import RUNTIME_BEFORE_THE_SETTING, RuntimeConfig
from vfil.runtime.tempo import TempoServo


def main() -> None:
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    args, changes = _split_changes(sys.argv[1:])
    if len(args) < 2:
        raise SystemExit(__doc__)
    root, name = Path(args[0]), args[1]
    settings = json.loads((root / "settings.json").read_text())
    src, plan_doc = settings["sources"], settings["plan"]
    plan = EvaluationPlan(
        methods=tuple(plan_doc["methods"]),
        heights_m=tuple(plan_doc["heights_m"]),
        labels_hz=tuple(plan_doc["labels_hz"]),
        trials=plan_doc["trials"],
        seed=plan_doc["seed"],
    )
    spec = next(s for s in plan.specs() if s.name == name)
    sources = Sources(
        vfil_checkpoint=Path(src["vfil_checkpoint"]) if src.get("vfil_checkpoint") else None,
        cfil_checkpoint=Path(src["cfil_checkpoint"]) if src.get("cfil_checkpoint") else None,
        dataset=Path(src["dataset"]),
        runtime=RuntimeConfig(**{**RUNTIME_BEFORE_THE_SETTING, **src["runtime"]}),
        leads_s=tuple(tuple(x) for x in src["leads_s"]),
    )
    record = next(
        r
        for r in json.loads((root / "results.json").read_text())
        if (r["method"], r["height_cm"], r["f_label"], r["trial"])
        == (spec.method, round(spec.height_m * 100, 6), spec.f_label_hz, spec.trial)
    )
    print(f"{name}: recorded {record['achieved_frequency_hz']} Hz, {record['reason']}")
    absent = sorted(set(RUNTIME_BEFORE_THE_SETTING) - set(src["runtime"]))
    if absent:  # an evaluation from before these settings existed: they ran as they were then
        print(
            "  not in settings.json, taken as before they existed: "
            + ", ".join(f"{k}={RUNTIME_BEFORE_THE_SETTING[k]!r}" for k in absent)
        )
    config = TrialConfig()
    changed = dataclasses.replace(sources, runtime=dataclasses.replace(sources.runtime, **changes))
    runs = [(None, sources)] + [(float(v), changed) for v in args[2:]]
    if changes and len(runs) == 1:
        runs.append((None, changed))
    for label, run_sources in runs:
        leader = make_leader(spec, run_sources, config.rig.sim.control_period_s, config)
        if label is not None:
            leader = dataclasses.replace(leader, label_range_hz=(label, label))
        logged = _Logged(leader)
        result, _ = run_trial(spec, logged, config, on_start=logged.attach)
        cmd, theta, tau = (np.array(v) for v in (logged.cmd, logged.theta, logged.tau))
        half = slice(len(theta) // 2, None)
        peak = (np.abs(tau[half]).max(axis=0) / logged.limits).max()
        what = "" if run_sources is sources else f" {changes}"
        print(
            f"  label input {leader.label_input_hz:g} Hz{what}: {result.achieved_frequency_hz} Hz, "
            f"{result.reason or 'success'}; peak servo torque {peak:.2f} of its limit; std "
            f"commanded/measured j1 {cmd[half, 0].std():.3f}/{theta[half, 0].std():.3f}, j6 "
            f"{cmd[half, 5].std():.3f}/{theta[half, 5].std():.3f} rad"
        )
        bound = getattr(leader, "offset_limit_rad", None)
        if bound is not None:
            ts = config.rig.sim.control_period_s
            band = run_sources.runtime.tempo_hysteresis_rad
            print("    " + _longest_half_stroke(cmd, theta, tau, bound, ts, spec.f_label_hz, band))


def _longest_half_stroke(
    cmd: np.ndarray,
    theta: np.ndarray,
    tau: np.ndarray,
    bound: np.ndarray,
    ts: float,
    f: float,
    band: float,
) -> str:
    """The longest time between two turning points of the base yaw (the tempo servo's Schmitt
    trigger, band ``band`` rad), or from the last one to the trial's end, and what the guard did
    in it: a stall shows the command held at the full bound one way while the follower's torque
    pushes the other (with the release on, the narrowed bound holds it inside the full one)."""
    servo = TempoServo(f, 0.5, ts, hysteresis_rad=band)
    turns = []
    for k, angle in enumerate(theta[:, 0]):
        before = servo.turns
        servo.observe(k, float(angle))
        if servo.turns != before:
            turns.append(k)
    if not turns:
        return "the base yaw never turned (no stroke)"
    turns.append(len(theta))  # the stretch after the last turning point counts too
    i = int(np.argmax(np.diff(turns)))
    a, b = turns[i], turns[i + 1]
    offset = cmd[a:b, 0] - theta[a:b, 0]
    held = np.abs(offset) >= 0.999 * float(np.asarray(bound)[0])
    return (
        f"longest half stroke {a * ts:.2f}-{b * ts:.2f} s{' (the end)' if b == len(theta) else ''}"
        f" ({(b - a) * ts * 2 * f:.1f} x 1/(2f)): "
        f"base yaw's command at the guard's full bound in {100 * held.mean():.0f} % of it, mean "
        "offset "
        f"{offset.mean():+.4f} rad, mean applied torque {tau[a:b, 0].mean():+.3f} N·m"
    )


def _split_changes(argv: list[str]) -> tuple[list[str], dict[str, object]]:
    """Positional arguments, and the RuntimeConfig fields each ``--set FIELD=VALUE`` replaces."""
    args, changes = [], {}
    items = iter(argv)
    for item in items:
        if item != "--set":
            args.append(item)
            continue
        field, sep, value = next(items, "").partition("=")
        if not sep or field not in {f.name for f in dataclasses.fields(RuntimeConfig)}:
            raise SystemExit(f"--set expects FIELD=VALUE with a RuntimeConfig field, got {field!r}")
        try:
            changes[field] = json.loads(value)
        except ValueError:
            changes[field] = value
    return args, changes


class _Logged:
    """A leader source that remembers each command, the follower's angles and servo torques."""

    def __init__(self, leader) -> None:
        self.leader, self.cmd, self.theta, self.tau = leader, [], [], []
        self.sim = None
        self.limits = None

    def attach(self, rig) -> None:
        self.sim = rig.sim
        self.limits = np.asarray(rig.sim.torque_limits_nm, dtype=float)

    def start(self, follower) -> None:
        self.leader.start(follower)

    def command(self, k, follower):
        command = self.leader.command(k, follower)
        self.cmd.append(command.theta.copy())
        self.theta.append(follower.theta.copy())
        self.tau.append(self.sim.applied_torque_nm[-1].copy())
        return command

    def close(self) -> None:
        self.leader.close()

    def __getattr__(self, name):  # model_step_control_steps, diagnostics, ...
        return getattr(self.leader, name)


if __name__ == "__main__":
    main()
