"""Mutation check over the safety and success code: each mutant must be killed by its tests.

Opt-in (slow): ``pytest -m slow tests/test_mutants.py``. For every mutant the harness copies
``src/`` into a temporary directory, applies the mutant as a source patch (one exact snippet
replaced), and runs the named killing tests against the copy in a fresh interpreter
(``PYTHONPATH`` first). The mutant is killed when those tests fail. A snippet that is no longer
in the source (the code moved) fails the check too, so that the table stays true. The list and
the last run's results are in docs/reliability.md.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutant:
    """A deliberate fault: ``old`` replaced by ``new`` in ``file`` (under src/vfil)."""

    name: str
    file: str
    old: str
    new: str
    tests: tuple[str, ...]


MUTANTS: tuple[Mutant, ...] = (
    Mutant(
        "a failed (stopped) trial can count as success",
        "eval/trial.py",
        '    if stats.stopped_by_supervisor:\n        return False, False, "supervisor stop"\n'
        '    if stats.failure is not None:\n        return False, False, "model fault"\n',
        "",
        (
            "tests/eval/test_trial.py::test_a_run_that_did_not_finish_is_never_a_success_whatever"
            "_its_trace_says",
        ),
    ),
    Mutant(
        "the loop's clock never counts its own overruns",
        "robot/clock.py",
        "            self.overruns += 1\n",
        "            pass\n",
        (
            "tests/runtime/test_supervisor.py::test_real_time_mode_counts_its_own_overruns_and_holds"
            "_after_each",
        ),
    ),
    Mutant(
        "result files written non-atomically",
        "atomic.py",
        '    with _temporary(path) as (_, fd), os.fdopen(fd, "wb") as f:\n',
        "    path.write_bytes(data)\n    return path\n"
        '    with _temporary(path) as (_, fd), os.fdopen(fd, "wb") as f:\n',
        ("tests/test_atomic.py",),
    ),
    Mutant(
        "no divergence check in the simulator",
        "robot/sim.py",
        '        raise FloatingPointError(f"simulation diverged',
        '        self._read_encoders()\n        return\n        raise FloatingPointError(f"simulation diverged',  # noqa: E501
        ("tests/robot/test_sim.py::test_a_diverging_simulation_is_stopped_not_silently_reset",),
    ),
    Mutant(
        "MuJoCo's silent reset of a diverged world left on",
        "robot/sim.py",
        "self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET",
        "pass",
        ("tests/robot/test_sim.py::test_a_diverging_simulation_is_stopped_not_silently_reset",),
    ),
    Mutant(
        "NaN training loss not detected",
        "train/trainer.py",
        "        if not math.isfinite(value):\n            raise TrainingError(",
        "        if False:\n            raise TrainingError(",
        (
            "tests/train/test_train_trainer.py::test_a_nan_training_loss_stops_the_run_with_a_clear"
            "_error",
        ),
    ),
    Mutant(
        "run_evaluation does not check its sources",
        "eval/run.py",
        "    sources.check(plan.methods)\n",
        "",
        (
            "tests/eval/test_evaluate_inputs.py::test_run_evaluation_checks_its_sources_before_it"
            "_touches_the_output",
        ),
    ),
    Mutant(
        "evaluate keeps stale traces from an earlier run",
        "eval/run.py",
        "        stale.unlink()",
        "        pass",
        ("tests/eval/test_evaluate_inputs.py::test_evaluate_drops_the_traces_of_an_earlier_plan",),
    ),
    Mutant(
        "no method check on the --vfil/--cfil checkpoint",
        "eval/protocol.py",
        "    if checkpoint.method != method:\n        raise ValueError(",
        "    if False:\n        raise ValueError(",
        (
            "tests/eval/test_evaluate_inputs.py::test_a_checkpoint_trained_for_the_other_method_or"
            "_for_none_is_refused",
        ),
    ),
    Mutant(
        "resolve_checkpoint accepts any path",
        "cli.py",
        "        return path.parent\n    raise FileNotFoundError(",
        "        return path.parent\n    return path\n    raise FileNotFoundError(",
        ("tests/eval/test_evaluate_inputs.py::test_resolve_checkpoint_accepts_only_a_checkpoint",),
    ),
    Mutant(
        "the manifest's episode count not checked",
        "data/dataset.py",
        '    count = _req(doc, "n_episodes", int, "manifest")\n'
        "    if isinstance(count, bool) or count != len(entries):",
        "    count = len(entries)\n    if False:",
        ("tests/data/test_storage.py::test_the_manifest_episode_count_must_be_present_and_right",),
    ),
    Mutant(
        "the supervisor passes every command",
        "supervisor.py",
        "if worst <= 0.0 and not missed:",
        "if True:",
        (
            "tests/runtime/test_supervisor.py::test_a_jumping_command_is_held_from_the_period_it"
            "_jumps",
        ),
    ),
    Mutant(
        "the supervisor ignores the joint range",
        "supervisor.py",
        "half + np.asarray(c.command_range_allowance_rad, dtype=float),",
        "half + np.inf,",
        (
            "tests/runtime/test_supervisor.py::test_a_command_driven_past_the_range_is_held_at_the"
            "_last_safe_command",
        ),
    ),
    Mutant(
        "the supervisor ignores the leader torque",
        "supervisor.py",
        "np.asarray(c.command_torque_limit_nm, dtype=float),",
        "np.full(n, np.inf),",
        (
            "tests/runtime/test_supervisor.py::test_a_leader_torque_over_the_servo_limit_is_not"
            "_passed_on",
        ),
    ),
    Mutant(
        "the deadline watchdog never stops the run",
        "supervisor.py",
        "if self._miss_streak >= c.max_deadline_misses:",
        "if False:",
        (
            "tests/runtime/test_supervisor.py::test_a_model_past_its_deadline_is_held_and_n_misses"
            "_in_a_row_stop_the_run",
        ),
    ),
    Mutant(
        "no hold on a model exception",
        "runtime/loop.py",
        "                except Exception as exc:  # any other fault of the model or the robot: "
        "hold\n                    follower.hold()\n",
        "                except Exception as exc:  # any other fault of the model or the robot: "
        "hold\n",
        (
            "tests/runtime/test_supervisor.py::test_a_model_exception_holds_the_arm_and_is_a_reported"
            "_failure",
        ),
    ),
    Mutant(
        "no hold on Ctrl-C",
        "runtime/loop.py",
        "        except KeyboardInterrupt:\n"
        "            if not held:\n                follower.hold()\n",
        "        except KeyboardInterrupt:\n            if not held:\n",
        ("tests/runtime/test_supervisor.py::test_ctrl_c_holds_the_arm_then_propagates",),
    ),
)


def _run_tests(src: Path, tests: tuple[str, ...]) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": f"{src}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    env.pop("PYTEST_ADDOPTS", None)
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-m", "", *tests],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_every_mutant_names_snippets_that_are_in_the_source():
    for m in MUTANTS:
        text = (ROOT / "src" / "vfil" / m.file).read_text()
        assert text.count(m.old) == 1, f"{m.name}: snippet not (or not once) in {m.file}"
        for test in m.tests:
            assert (ROOT / test.split("::")[0]).is_file(), f"{m.name}: no {test}"


@pytest.mark.slow
@pytest.mark.parametrize("mutant", MUTANTS, ids=[m.name for m in MUTANTS])
def test_the_mutant_is_killed(mutant: Mutant, tmp_path: Path):
    src = tmp_path / "src"
    shutil.copytree(ROOT / "src", src, ignore=shutil.ignore_patterns("__pycache__"))
    path = src / "vfil" / mutant.file
    text = path.read_text()
    assert text.count(mutant.old) == 1, f"snippet not (or not once) in {mutant.file}"
    path.write_text(text.replace(mutant.old, mutant.new))
    env = {**os.environ, "PYTHONPATH": f"{src}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    where = subprocess.run(
        [sys.executable, "-c", "import vfil; print(vfil.__file__)"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert Path(where).is_relative_to(src), f"the copy is not the one imported: {where}"
    # The killing tests pass on the real source (the suite shows it) and must fail here (exit
    # 1: tests failed, not 2: a patch that broke the import).
    result = _run_tests(src, mutant.tests)
    assert result.returncode != 0, f"survived: {mutant.name}\n{result.stdout[-2000:]}"
    assert result.returncode == 1, result.stdout[-2000:] + result.stderr[-2000:]
