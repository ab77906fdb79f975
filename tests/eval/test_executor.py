"""Executors: the local pool and Ray give the same records as running the jobs inline."""

import json

import pytest

from vfil.eval.executor import LocalExecutor, RayExecutor, make_executor
from vfil.eval.protocol import EvaluationPlan, Sources
from vfil.eval.run import run_evaluation
from vfil.eval.trial import TrialConfig


def square_plus(x: int, y: int) -> int:
    return x * x + y


def test_local_pool_and_inline_give_the_same_results_by_index():
    jobs = [(i, 10 * i) for i in range(7)]
    inline = dict(LocalExecutor(1).map_unordered(square_plus, jobs))
    pooled = dict(LocalExecutor(2).map_unordered(square_plus, jobs))
    assert inline == pooled == {i: i * i + 10 * i for i in range(7)}


def test_make_executor_chooses_ray_only_with_an_address():
    assert make_executor(2, None, 5) == LocalExecutor(2)
    assert make_executor(8, None, 3) == LocalExecutor(3)  # never more workers than jobs
    assert make_executor(None, "auto", 5) == RayExecutor("auto")
    with pytest.raises(ValueError, match="workers"):
        LocalExecutor(0)


@pytest.fixture(scope="module")
def demos(one_demo_dataset):
    return one_demo_dataset(14.0, 7)


def _records(path):
    # real_time_factor is the wall clock's, not the trial's: everything else must agree.
    return [
        {k: v for k, v in r.items() if k != "real_time_factor"}
        for r in json.loads((path / "results.json").read_text())
    ]


def test_ray_gives_the_records_the_local_pool_gives(demos, tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install 'vfil[ray]'")
    plan = EvaluationPlan(
        methods=("playback",), heights_m=(0.10,), labels_hz=(0.6, 1.0), trials=1, seed=3
    )
    config = TrialConfig(duration_s=12.0)
    sources = Sources(dataset=demos)
    run_evaluation(tmp_path / "local", plan, sources, config, workers=2, show_progress=False)
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        run_evaluation(
            tmp_path / "ray", plan, sources, config, show_progress=False, ray_address="local"
        )
    finally:
        ray.shutdown()
    assert _records(tmp_path / "ray") == _records(tmp_path / "local")
    assert len(list((tmp_path / "ray" / "traces").glob("*.npz"))) == 2
