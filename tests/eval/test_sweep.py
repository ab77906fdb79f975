"""The frequency sweep: its grid, the range where a method follows the command, the figure."""

import pytest

from vfil.eval.sweep import (
    following_ranges,
    sweep_labels,
    sweep_plot,
    sweep_points,
    sweep_table,
)
from vfil.eval.trial import TrialResult


def result(method, f, achieved, success=True):
    return TrialResult(
        method=method,
        height_cm=15.0,
        f_label=f,
        trial=0,
        seed=0,
        success=success,
        achieved_frequency_hz=achieved,
        contact_kept=success,
        grasped=True,
        wiped=success,
        grasp_time_s=3.0,
        first_loss_time_s=None,
        stroke_amplitude_m=0.03,
        model_steps=100,
        failure=None,
        real_time_factor=10.0,
        on_tempo=success and abs(achieved / f - 1) <= 0.1,
        reason=None if success else "lost contact",
    )


def test_sweep_labels_cover_the_range_and_refuse_nonsense():
    assert sweep_labels(0.1, 2.0, 0.1) == tuple(round(0.1 * i, 6) for i in range(1, 21))
    assert sweep_labels(0.5, 0.5, 0.1) == (0.5,)
    with pytest.raises(ValueError, match="start <= stop"):
        sweep_labels(1.0, 0.5, 0.1)
    with pytest.raises(ValueError, match="at most 200"):
        sweep_labels(0.001, 2.0, 0.001)


def test_following_ranges_split_where_a_method_leaves_the_band():
    rows = [
        result("vfil", 0.2, 0.199),
        result("vfil", 0.4, 0.41),  # within 5 %
        result("vfil", 0.6, 0.5),  # -17 %: out
        result("vfil", 0.8, 0.79),
        result("vfil", 1.0, 1.02),
        result("vfil", 1.2, 0.0, success=False),  # no success: out
        result("cfil", 0.2, 0.6),
        result("cfil", 0.6, 0.6),
    ]
    points = sweep_points(rows)
    assert following_ranges(points, "vfil") == [(0.2, 0.4), (0.8, 1.0)]
    assert following_ranges(points, "cfil") == [(0.6, 0.6)]
    table = sweep_table(points)
    assert "| 0.6 | 1/1 | 0/1 | -16.7 % | 1/1 | 1/1 | +0.0 % |" in table


def test_sweep_plot_writes_a_png(tmp_path):
    rows = [result("vfil", f, f * 1.01) for f in (0.2, 0.6, 1.0)]
    path = sweep_plot(sweep_points(rows), tmp_path / "s.png", 15.0, trained_hz=(0.4, 0.6, 0.8))
    assert path.read_bytes()[:4] == b"\x89PNG"
