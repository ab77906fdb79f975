"""Autonomous trials: the success criterion on traces, trace files, and a real playback trial."""

import json
from pathlib import Path

import numpy as np
import pytest

from vfil.eval.playback import playback_demonstration
from vfil.eval.protocol import EvaluationPlan, Sources
from vfil.eval.run import recompute_from_traces, run_evaluation
from vfil.eval.trial import TrialConfig
from vfil.tasks.wiping import TrialTrace, WipingTask

RATE = 100


def synthetic_trace(
    *,
    grasp_at_s=5.0,
    palm_on_handle=True,
    eraser_moves=True,
    off_at_s=None,
    off_s=0.04,
    lift_at_s=None,
    f_hz=1.0,
    f_label_hz=None,
    duration_s=20.0,
    grasp_offset_m=0.0,
) -> TrialTrace:
    """A trace that wipes at ``f_hz`` from ``grasp_at_s``; the force drops to 0 for ``off_s``
    from ``off_at_s``, or the felt lifts 3 mm for ``off_s`` from ``lift_at_s``."""
    t = np.arange(int(duration_s * RATE)) / RATE
    grasped = t >= grasp_at_s
    y = np.where(grasped, 0.04 * np.sin(2 * np.pi * f_hz * (t - grasp_at_s)), 0.0)
    hand = np.stack([np.full_like(t, 0.28), y, np.full_like(t, 0.16)], axis=1)
    handle = hand.copy() if palm_on_handle else hand + np.array([0.0, 0.0, 0.05])
    if not eraser_moves:
        handle[:, 1] = 0.0  # the hand grasps, then slides off and waves beside a resting eraser
    gripper = np.where(grasped, -0.05, 0.6)
    n = int(duration_s * 500)
    force = np.full(n, 4.0)
    gap = np.full(n, -0.001)
    if off_at_s is not None:
        force[int(off_at_s * 500) : int(off_at_s * 500) + round(off_s * 500)] = 0.0
    if lift_at_s is not None:
        gap[int(lift_at_s * 500) : int(lift_at_s * 500) + round(off_s * 500)] = 0.003
    return TrialTrace(
        t,
        hand,
        handle,
        gripper,
        force > 0,
        500.0,
        np.arange(0, duration_s, 0.04),
        normal_force_n=force,
        felt_gap_m=gap,
        tilt_rad=np.zeros_like(t),
        palm_on_handle_m=hand - handle - np.array([0.0, grasp_offset_m, 0.0]),
        handle_half_size_m=(0.007, 0.025),
        f_label_hz=f_hz if f_label_hz is None else f_label_hz,
        duration_s=duration_s,
    )


def test_measure_a_good_trial():
    m = WipingTask().measure(synthetic_trace())
    assert m["grasped"] and m["contact_kept"] and m["wiped"]
    assert m["success"] and m["on_tempo"] and m["reason"] is None
    assert m["grasp_time_s"] == pytest.approx(5.0)
    assert m["wipe_time_s"] == pytest.approx(15.0)
    assert m["achieved_frequency_hz"] == pytest.approx(1.0, rel=0.01)


@pytest.mark.parametrize("kind", ["off_at_s", "lift_at_s"])
def test_a_gap_just_under_the_window_is_kept_and_just_over_is_lost(kind):
    window = WipingTask().contact.window_s
    under = WipingTask().measure(synthetic_trace(**{kind: 10.0}, off_s=window - 0.002))
    over = WipingTask().measure(synthetic_trace(**{kind: 10.0}, off_s=window + 0.002))
    assert under["contact_kept"] and under["success"]
    assert not over["contact_kept"] and not over["success"]
    assert over["reason"] == "lost contact"
    assert over["first_loss_time_s"] == pytest.approx(10.0, abs=0.003)


def test_a_weak_press_is_a_loss_but_a_light_one_is_not():
    config = WipingTask()
    light = synthetic_trace()
    light.normal_force_n[:] = config.contact.min_normal_force_n + 0.01
    assert config.measure(light)["contact_kept"]
    weak = synthetic_trace()
    weak.normal_force_n[:] = config.contact.min_normal_force_n - 0.01
    assert config.measure(weak)["reason"] == "lost contact"


def test_losing_contact_before_the_grasp_does_not_count():
    assert WipingTask().measure(synthetic_trace(off_at_s=2.0, off_s=1.0))["contact_kept"]


def test_a_late_grasp_fails_as_its_own_kind():
    config = WipingTask()
    need = config.required_wipe_s(1.0)
    late = config.measure(synthetic_trace(grasp_at_s=40.0 - need + 0.5, duration_s=40.0))
    assert late["grasped"] and late["contact_kept"] and not late["success"]
    assert late["reason"] == "grasped too late"
    in_time = config.measure(synthetic_trace(grasp_at_s=40.0 - need - 0.5, duration_s=40.0))
    assert in_time["success"]


def test_required_wipe_time_covers_two_cycles_at_slow_labels():
    config = WipingTask()
    assert config.required_wipe_s(1.4) == config.min_wipe_s
    assert config.required_wipe_s(0.1) == pytest.approx(20.0)


def test_an_off_tempo_wipe_is_a_success_but_not_on_tempo():
    slow = WipingTask().measure(synthetic_trace(f_hz=0.85, f_label_hz=1.0))
    assert slow["success"] and not slow["on_tempo"]
    assert slow["reason"] == "off tempo"
    near = WipingTask().measure(synthetic_trace(f_hz=0.95, f_label_hz=1.0))
    assert near["success"] and near["on_tempo"] and near["reason"] is None


@pytest.mark.parametrize(("offset_m", "grasped"), [(0.019, True), (-0.028, True), (0.035, False)])
def test_a_grasp_anywhere_along_the_handle_counts(offset_m, grasped):
    m = WipingTask().measure(synthetic_trace(grasp_offset_m=offset_m))
    assert m["grasped"] is grasped
    assert m["reason"] == (None if grasped else "never grasped")


def test_no_grasp_and_no_wiping_are_caught():
    never = WipingTask().measure(synthetic_trace(palm_on_handle=False))
    assert not never["grasped"] and never["reason"] == "never grasped"
    waving = WipingTask().measure(synthetic_trace(eraser_moves=False))
    assert not waving["wiped"] and waving["reason"] == "did not wipe"


def test_trace_round_trip_without_pickle(tmp_path):
    trace = synthetic_trace(off_at_s=7.0)
    path = trace.save(tmp_path / "t.npz")
    back = TrialTrace.load(path)
    np.testing.assert_array_equal(back.contact, trace.contact)
    np.testing.assert_array_equal(back.handle_top_m, trace.handle_top_m)
    np.testing.assert_allclose(back.normal_force_n, trace.normal_force_n, rtol=1e-6)
    assert back.f_label_hz == trace.f_label_hz and back.duration_s == trace.duration_s
    assert WipingTask().measure(back) == WipingTask().measure(trace)
    assert not list(tmp_path.glob(".*tmp"))


def test_a_trace_of_another_format_is_refused(tmp_path):
    path = tmp_path / "old.npz"
    np.savez(path, n_contact=np.array(3))
    with pytest.raises(ValueError, match="trace format 1"):
        TrialTrace.load(path)


def test_format_5_holds_replay_and_supervisor_events_and_formats_3_and_4_still_load(tmp_path):
    from dataclasses import replace

    events = np.array([[120, 3, 4], [400, 250, 7]], np.int64)
    qpos = np.random.default_rng(0).normal(size=(10, 4)).astype(np.float32)
    trace = replace(
        synthetic_trace(),
        qpos=qpos,
        replay_rate_hz=50.0,
        mjcf="<mujoco/>",
        supervisor_events=events,
    )
    path = trace.save(tmp_path / "t.npz")
    with np.load(path) as z:
        assert int(z["trace_format"]) == 5
        full = {k: z[k] for k in z.files}
    back = TrialTrace.load(path)
    np.testing.assert_array_equal(back.supervisor_events, events)
    np.testing.assert_array_equal(back.qpos, qpos)
    assert back.mjcf == "<mujoco/>" and back.replay_rate_hz == 50.0
    replay_keys, event_keys = ("qpos", "replay_rate_hz", "mjcf"), ("supervisor_events",)
    # Format 4 as each branch wrote it (replay states, or supervisor events), and format 3.
    for version, dropped in ((4, event_keys), (4, replay_keys), (3, replay_keys + event_keys)):
        old = {k: v for k, v in full.items() if k not in dropped}
        old["trace_format"] = np.array(version)
        np.savez(tmp_path / "old.npz", **old)
        loaded = TrialTrace.load(tmp_path / "old.npz")
        assert (loaded.qpos is None) == ("qpos" in dropped)
        expected = np.zeros((0, 3), np.int64) if "supervisor_events" in dropped else events
        np.testing.assert_array_equal(loaded.supervisor_events, expected)
        assert WipingTask().measure(loaded) == WipingTask().measure(trace)
    full["trace_format"] = np.array(6)
    np.savez(tmp_path / "new.npz", **full)
    with pytest.raises(ValueError, match="trace format 6, this vfil reads formats 3, 4, 5"):
        TrialTrace.load(tmp_path / "new.npz")


@pytest.fixture(scope="module")
def demos(one_demo_dataset) -> Path:
    return one_demo_dataset(18.0, 2)


def test_playback_evaluation_writes_results_tables_plots_and_traces(demos, tmp_path):
    plan = EvaluationPlan(
        methods=("playback",), heights_m=(0.10,), labels_hz=(0.6, 1.0), trials=1, seed=4
    )
    config = TrialConfig(duration_s=16.0)
    results, _ = run_evaluation(
        tmp_path, plan, Sources(dataset=demos), config, workers=2, show_progress=False
    )
    records = json.loads((tmp_path / "results.json").read_text())
    assert len(records) == 2
    for key in (
        "method",
        "height_cm",
        "f_label",
        "trial",
        "seed",
        "success",
        "achieved_frequency_hz",
    ):
        assert all(key in r for r in records)
    at_label = {r["f_label"]: r for r in records}
    assert at_label[0.6]["success"]  # replaying the demonstration at its own speed works
    assert at_label[0.6]["achieved_frequency_hz"] == pytest.approx(0.6, rel=0.03)
    table = (tmp_path / "table.md").read_text()
    assert "| Height (cm) | 0.6 Hz | 1 Hz | Total |" in table
    assert "| Total |" in table
    assert (tmp_path / "frequencies_playback.png").read_bytes()[:4] == b"\x89PNG"
    settings = json.loads((tmp_path / "settings.json").read_text())
    assert settings["plan"]["seed"] == 4
    recomputed = {row["trace"]: row for row in recompute_from_traces(tmp_path, config)}
    for r in results:
        row = recomputed[f"playback_h10_f{r.f_label:g}_t0.npz"]
        assert row["contact_kept"] == r.contact_kept
        assert row["achieved_frequency_hz"] == r.achieved_frequency_hz


def test_playback_needs_a_matching_demonstration(demos):
    with pytest.raises(ValueError, match=r"no 0\.6 Hz demonstration at 15 cm"):
        playback_demonstration(demos, 0.15, 0.6)


def test_plan_refuses_methods_without_a_source():
    with pytest.raises(ValueError, match=r"no source for vfil \(--vfil RUN\)"):
        Sources().check(("vfil",))
    with pytest.raises(ValueError, match="methods"):
        EvaluationPlan(methods=("dmp",))


def _stats(failure, stopped=None):
    from vfil.runtime.loop import LoopStats
    from vfil.supervisor import SupervisorReport

    return LoopStats(10, 0.1, 0.02, 0, 0.01, failure, SupervisorReport(stopped=stopped))


def test_a_run_that_did_not_finish_is_never_a_success_whatever_its_trace_says():
    from vfil.eval.trial import verdict

    measured = {"success": True, "on_tempo": True, "reason": None}
    assert verdict(measured, _stats(None)) == (True, True, None)
    stopped = _stats("t=1.000 s: SupervisorStop: ...", stopped="command jump")
    assert verdict(measured, stopped) == (False, False, "supervisor stop")
    fault = _stats("t=1.000 s: PolicyError: model output is not finite", stopped=None)
    assert verdict(measured, fault) == (False, False, "model fault")
    raised = _stats("t=1.000 s: RuntimeError: boom", stopped="exception")
    assert verdict(measured, raised) == (False, False, "model fault")


def test_a_trial_the_supervisor_stops_is_recorded_as_stopped_with_the_trace_that_ran():
    # The base yaw commanded toward and past its range at 4.4 rad/s: the supervisor holds the
    # last safe command, then stops the trial. Its record and trace are what ran, not a crash
    # on the samples never recorded.
    from vfil.eval.trial import TrialSpec, run_trial
    from vfil.runtime.leaders import PlaybackLeader

    class Runaway:
        def start(self, follower):
            t = np.arange(5000)[:, None] / 500.0
            velocity = np.zeros(7)
            velocity[0] = 4.4
            theta = np.asarray(follower.theta, dtype=float) + t * velocity
            omega = np.broadcast_to(velocity, theta.shape).copy()
            self.inner = PlaybackLeader(theta, omega, np.zeros_like(theta), 500.0, 0.6)

        def command(self, k, follower):
            return self.inner.command(k, follower)

        def close(self):
            pass

    config = TrialConfig(duration_s=4.0)
    result, trace = run_trial(TrialSpec("playback", 0.10, 0.6, 0, 7), Runaway(), config)
    assert result.reason == "supervisor stop" and not result.success
    ran = round(trace.duration_s * 500)
    assert 0 < ran < 2000 and len(trace.felt_gap_m) == len(trace.contact) == ran
    assert np.isfinite(trace.felt_gap_m).all() and np.isfinite(trace.gripper_rad).all()
    assert len(trace.time_s) == -(-ran // 5) and trace.time_s[-1] <= trace.duration_s
