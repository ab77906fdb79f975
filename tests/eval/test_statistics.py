"""Wilson intervals against values computed by hand and their limits."""

import pytest

from vfil.eval.statistics import wilson_interval


def test_wilson_interval_known_values():
    # 21/40: the figure [0.37, 0.67]; 5/5: [0.566, 1].
    lo, hi = wilson_interval(21, 40)
    assert lo == pytest.approx(0.3750, abs=1e-3) and hi == pytest.approx(0.6706, abs=1e-3)
    lo, hi = wilson_interval(5, 5)
    assert lo == pytest.approx(0.5655, abs=1e-3) and hi == 1.0
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-3)


def test_wilson_interval_contains_the_estimate_and_narrows_with_trials():
    for k, n in [(1, 3), (7, 10), (34, 40)]:
        lo, hi = wilson_interval(k, n)
        assert lo <= k / n <= hi
    assert wilson_interval(34, 40)[1] - wilson_interval(34, 40)[0] < (
        wilson_interval(17, 20)[1] - wilson_interval(17, 20)[0]
    )


def test_wilson_interval_refuses_impossible_counts():
    with pytest.raises(ValueError):
        wilson_interval(6, 5)
    assert wilson_interval(0, 0) == (0.0, 1.0)
