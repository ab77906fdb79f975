"""The paper's protocol on real arms, run on the emulated Dynamixel bus: trials from the start
pose, the achieved frequency from the encoders, the verdicts, the lead measured on the arm, a
session that stops on the arm's own safety and goes on with --resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from arms_testing import EMULATED_CONTROL, record_emulated
from vfil.cli import main
from vfil.data import append_episode
from vfil.eval.arms import ArmsSession, arms_table, evaluate_on_arms
from vfil.eval.latency import replay_tracking_lag
from vfil.eval.playback import playback_demonstration
from vfil.eval.protocol import EvaluationPlan, Sources
from vfil.rig import Rig
from vfil.robot.dynamixel import DynamixelConfig
from vfil.robot.dynamixel_check import emulated_pair
from vfil.runtime.interpolation import RuntimeConfig
from vfil.tasks.wiping import START_POSE_RAD
from vfil.teleop.arms import ArmsRecording

SESSION = ArmsSession(duration_s=3.0, to_start_s=0.5, measure_from_s=1.0, control=EMULATED_CONTROL)


@pytest.fixture(scope="module")
def arms_demos(tmp_path_factory) -> Path:
    """A dataset of one 0.6 Hz demonstration recorded on emulated arms (5.5 s, 0.25 s lead-in):
    three strokes for playback to loop."""
    out = tmp_path_factory.mktemp("arms_demos")
    episode = record_emulated(ArmsRecording(0.6, 0.15, duration_s=5.5, lead_in_s=0.25))
    append_episode(out, episode)
    return out


def _follower():
    pair, buses, _ = emulated_pair(DynamixelConfig(), leader=False, pose_rad=START_POSE_RAD)
    return pair, buses[0]


def test_playback_on_the_arm_wipes_at_the_label_and_is_judged(arms_demos, tmp_path) -> None:
    """Two playback trials at 1.4 Hz: each starts from the start pose, its frequency measured
    from the encoders is the label's, each verdict is recorded; table.md counts them."""
    plan = EvaluationPlan(methods=("playback",), heights_m=(0.15,), labels_hz=(1.4,), trials=2)
    verdicts = iter([True, False])
    pair, _ = _follower()
    with pair:
        results = evaluate_on_arms(
            tmp_path / "ev",
            pair,
            plan,
            Sources(dataset=arms_demos, runtime=RuntimeConfig(lead=0.0)),
            SESSION,
            judge=lambda spec, result: next(verdicts),
            log=lambda line: None,
        )
    assert [r.success for r in results] == [True, False]
    for r in results:
        assert r.failure is None and r.control_steps == 1500
        assert r.achieved_frequency_hz == pytest.approx(1.4, rel=0.03)
    saved = json.loads((tmp_path / "ev" / "results.json").read_text())
    assert [t["success"] for t in saved["trials"]] == [True, False]
    table = (tmp_path / "ev" / "table.md").read_text()
    assert "| playback | 15 | 1.4 | 1/2 of 2 |" in table
    settings = json.loads((tmp_path / "ev" / "settings.json").read_text())
    assert settings["judged_by"] == "experimenter" and settings["robot"] == "DynamixelPair"


def test_the_lead_is_measured_on_the_arm(arms_demos) -> None:
    """Replaying the f0 demonstration on the emulated follower measures a small positive lag
    on j1, the joint the demonstration moves."""
    demo, loop = playback_demonstration(arms_demos, 0.15, 0.6)
    pair, _ = _follower()
    with pair:
        replay = replay_tracking_lag(Rig(pair, EMULATED_CONTROL), demo, loop, 1.0, 0.6)
    assert replay.failure is None
    assert 0 in replay.joints
    assert 0.0 < replay.lag_s < 0.02


def test_a_safety_stop_ends_the_session_and_keeps_its_trials(arms_demos, tmp_path) -> None:
    """A servo too hot after the first trial: the arm turns torque off, the session stops with
    the first trial kept, and --resume runs only the second."""
    plan = EvaluationPlan(methods=("playback",), heights_m=(0.15,), labels_hz=(1.0,), trials=2)
    sources = Sources(dataset=arms_demos, runtime=RuntimeConfig(lead=0.0))
    out = tmp_path / "ev"
    pair, bus = _follower()
    heat = iter([False, True])

    def before(spec) -> None:
        if next(heat):
            bus.servos[5].temperature_c = 90.0

    with pair, pytest.raises(RuntimeError, match="session stopped after playback_h15_f1_t1"):
        evaluate_on_arms(out, pair, plan, sources, SESSION, before_trial=before, log=print)
    saved = json.loads((out / "results.json").read_text())["trials"]
    assert [t["failure"] is None for t in saved] == [True, False]
    assert "SafetyStop" in saved[1]["failure"] and "above the 70 °C limit" in saved[1]["failure"]
    with pytest.raises(ValueError, match="pass --resume"):
        evaluate_on_arms(out, *_follower()[:1], plan, sources, SESSION, log=print)
    other = Sources(dataset=arms_demos, runtime=RuntimeConfig(lead=0.0, tempo_limit=1.5))
    with pytest.raises(ValueError, match=r"runtime of the session it continues .*tempo_limit"):
        evaluate_on_arms(out, *_follower()[:1], plan, other, SESSION, resume=True, log=print)
    # A session from before the release existed ran without it: resuming it with it is refused.
    settings_path = out / "settings.json"
    recorded = settings_path.read_text()
    older = json.loads(recorded)
    del older["runtime"]["guard_release_s"]
    settings_path.write_text(json.dumps(older))
    with pytest.raises(ValueError, match="differs in guard_release_s"):
        evaluate_on_arms(out, *_follower()[:1], plan, sources, SESSION, resume=True, log=print)
    settings_path.write_text(recorded)
    # resume: the first trial (finished) is kept, the stopped one is kept too (it is a result)
    pair, _ = _follower()
    with pair:
        again = evaluate_on_arms(out, pair, plan, sources, SESSION, resume=True, log=print)
    assert [r.to_dict() for r in again] == saved


def test_vfil_evaluate_on_emulated_arms(arms_demos, tmp_path, capsys) -> None:
    """The command end to end: playback on the emulated follower, nobody judging."""
    out = tmp_path / "ev"
    argv = [
        "evaluate", "--robot", "dynamixel", "--emulate", "--data", str(arms_demos),
        "--methods", "playback", "--labels", "1.0", "--heights-cm", "15", "--trials", "1",
        "--seconds", "2.5", "--out", str(out),
    ]  # fmt: skip
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "| playback | 15 | 1 | 0/0 of 1 | - |" in printed
    assert json.loads((out / "settings.json").read_text())["judged_by"].startswith("nobody")


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--workers", "2"], "--workers: only for --robot sim"),
        (["--ray", "auto"], "--ray: only for --robot sim"),
    ],
)
def test_evaluate_on_arms_refuses_simulator_options(arms_demos, tmp_path, capsys, extra, match):
    argv = ["evaluate", "--robot", "dynamixel", "--emulate", "--data", str(arms_demos)]
    code = main([*argv, "--methods", "playback", "--out", str(tmp_path / "ev"), *extra])
    assert code == 2 and match in capsys.readouterr().err


def test_the_table_counts_only_judged_trials() -> None:
    from vfil.eval.arms import ArmsTrialResult

    def trial(k: int, success: bool | None, hz: float | None) -> ArmsTrialResult:
        return ArmsTrialResult(
            "vfil", 10.0, 0.6, k, success, hz, 0.05, None, 100, 10, 0, 0.0, None, 1.0
        )

    table = arms_table([trial(0, True, 0.6), trial(1, None, 0.66), trial(2, False, None)])
    row = next(line for line in table.splitlines() if line.startswith("| vfil"))
    assert row.startswith("| vfil | 10 | 0.6 | 1/2 of 3 | 9–91 % | 0.630 | +5.0 | 0 |")
    assert np.isfinite(0.630)
