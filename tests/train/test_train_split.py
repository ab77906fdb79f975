"""The validation split is by demonstration: seeded, one per label, never both sides."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from train_testing import PAPER_GRID, wiping_episode

from vfil.train import Split, split_demonstrations
from vfil.train.sequences import sequences_for_demos

LABELS = [f for f, _ in PAPER_GRID]
HEIGHTS = [h for _, h in PAPER_GRID]


def test_default_split_is_one_demo_per_label_at_alternating_heights() -> None:
    split = split_demonstrations(LABELS, HEIGHTS, 3, seed=0)
    assert len(split.val) == 3 and len(split.train) == 15
    assert sorted(LABELS[i] for i in split.val) == [0.4, 0.6, 0.8]
    heights = [HEIGHTS[i] for i in sorted(split.val, key=lambda i: LABELS[i])]
    assert heights[0] != heights[1] and heights[1] != heights[2]  # alternating
    assert set(split.train) | set(split.val) == set(range(18))


def test_split_is_seeded_and_reproducible() -> None:
    a = split_demonstrations(LABELS, HEIGHTS, 3, seed=5)
    assert a == split_demonstrations(LABELS, HEIGHTS, 3, seed=5)
    seen = {split_demonstrations(LABELS, HEIGHTS, 3, seed=s).val for s in range(12)}
    assert len(seen) > 3  # the seed does choose


def test_zero_held_out_trains_on_all_and_too_many_is_refused() -> None:
    split = split_demonstrations(LABELS, HEIGHTS, 0)
    assert split.val == () and split.train == tuple(range(18))
    with pytest.raises(ValueError, match="leaves no training demonstration"):
        split_demonstrations(LABELS, HEIGHTS, 18)
    with pytest.raises(ValueError, match="val_demos must be an integer ≥ 0"):
        split_demonstrations(LABELS, HEIGHTS, -1)
    with pytest.raises(ValueError, match="both sides"):
        Split(train=(0, 1), val=(1,))
    with pytest.raises(ValueError, match="training side is empty"):
        Split(train=(), val=(0,))


def test_no_demonstration_has_offsets_on_both_sides() -> None:
    grid = PAPER_GRID[::3]  # six demonstrations, one per (label, height)
    episodes = {i: wiping_episode(f, h, seed=i, duration_s=1.0) for i, (f, h) in enumerate(grid)}
    split = split_demonstrations([f for f, _ in grid], [h for _, h in grid], 3, seed=1)
    train = sequences_for_demos({i: episodes[i] for i in split.train}, "vfil")
    val = sequences_for_demos({i: episodes[i] for i in split.val}, "vfil")
    assert {s.demo for s in train}.isdisjoint({s.demo for s in val})
    assert len(train) == 20 * len(split.train) and len(val) == 20 * len(split.val)


@settings(max_examples=60, deadline=None)
@given(
    labels=st.lists(st.sampled_from([0.2, 0.4, 0.6, 0.8, 1.0]), min_size=1, max_size=30),
    data=st.data(),
)
def test_random_datasets_split_into_disjoint_sides(
    labels: list[float], data: st.DataObject
) -> None:
    heights = data.draw(
        st.lists(st.sampled_from([0.1, 0.15]), min_size=len(labels), max_size=len(labels))
    )
    n_val = data.draw(st.integers(0, len(labels) - 1))
    seed = data.draw(st.integers(0, 2**32))
    split = split_demonstrations(labels, heights, n_val, seed)
    assert len(split.val) == n_val
    assert set(split.train).isdisjoint(split.val)
    assert set(split.train) | set(split.val) == set(range(len(labels)))
    # as many labels as possible are represented among the held-out demonstrations
    assert len({labels[i] for i in split.val}) == min(n_val, len(set(labels)))


def test_split_round_trips_through_json() -> None:
    split = split_demonstrations(LABELS, HEIGHTS, 3, seed=2)
    assert Split.from_dict(split.to_dict()) == split
    assert np.all(np.diff(split.train) > 0)
