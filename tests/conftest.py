"""Shared fixtures: small demonstration datasets, collected once per session per setting."""

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import pytest

from vfil.teleop.collect import CollectionPlan, collect_to_directory
from vfil.teleop.demonstration import CollectionConfig


@pytest.fixture(scope="session")
def one_demo_dataset(tmp_path_factory) -> Callable[[float, int], Path]:
    """A dataset of one 0.6 Hz demonstration at 10 cm, ``trial_s`` long, from ``seed``."""
    made: dict[tuple[float, int], Path] = {}

    def collect(trial_s: float, seed: int) -> Path:
        if (trial_s, seed) not in made:
            out = tmp_path_factory.mktemp(f"demos_{trial_s:g}s_seed{seed}")
            config = CollectionConfig()
            short = replace(config, operator=replace(config.operator, trial_s=trial_s))
            plan = CollectionPlan(frequencies_hz=(0.6,), heights_m=(0.10,), repeats=1, seed=seed)
            collect_to_directory(out, plan, short, workers=1, show_progress=False)
            made[trial_s, seed] = out
        return made[trial_s, seed]

    return collect
