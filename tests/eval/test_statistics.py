"""Wilson intervals against values computed by hand and their limits."""

import pytest

from vfil.eval.statistics import bootstrap_interval, wilson_interval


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


def test_bootstrap_is_seeded_and_brackets_the_pooled_rate():
    groups = [[1, 1, 0, 1, 0], [1, 0, 0, 1, 1], [1, 1, 1, 0, 1]]
    a = bootstrap_interval(groups, seed=3)
    assert a == bootstrap_interval(groups, seed=3)
    assert a[0] <= 10 / 15 <= a[1]
    assert bootstrap_interval([[1] * 5, [1] * 5]) == (1.0, 1.0)
    assert bootstrap_interval([[0] * 5]) == (0.0, 0.0)


def test_bootstrap_widens_when_training_seeds_disagree():
    agree = bootstrap_interval([[1, 0] * 5, [0, 1] * 5], seed=0)
    disagree = bootstrap_interval([[1] * 10, [0] * 10], seed=0)
    assert disagree[1] - disagree[0] > 2 * (agree[1] - agree[0])
    assert disagree[0] == 0.0 and disagree[1] == 1.0
    assert 0.25 < agree[0] < 0.4 and 0.6 < agree[1] < 0.75
    # with one seed it is a plain bootstrap over trials, close to Wilson for 21/40
    lo, hi = bootstrap_interval([[1] * 21 + [0] * 19], seed=0, resamples=4000)
    wlo, whi = wilson_interval(21, 40)
    assert abs(lo - wlo) < 0.04 and abs(hi - whi) < 0.04


def test_bootstrap_refuses_empty_groups_and_bad_outcomes():
    with pytest.raises(ValueError, match="at least one group"):
        bootstrap_interval([])
    with pytest.raises(ValueError, match="at least one group"):
        bootstrap_interval([[1], []])
    with pytest.raises(ValueError, match=r"outcomes must lie in \[0, 1\]"):
        bootstrap_interval([[2]])
    with pytest.raises(ValueError, match="resamples must be an integer ≥ 1, got 0"):
        bootstrap_interval([[1]], resamples=0)
