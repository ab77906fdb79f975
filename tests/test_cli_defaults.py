"""Every CLI default that a config dataclass also holds is the dataclass's: defaults written once.

The parser is built without importing the heavy layers (``vfil --help`` stays fast), so its
defaults are literals; this test holds each against the dataclass field it feeds, and fails the
moment one of the two changes alone.
"""

from __future__ import annotations

import argparse

import pytest

from vfil.cli import build_parser
from vfil.data.normalization import NormalizationConfig
from vfil.eval.protocol import EvaluationPlan
from vfil.eval.selection import SelectionConfig
from vfil.reproduce import ReproduceConfig
from vfil.robot.scene import SceneConfig
from vfil.runtime.interpolation import RuntimeConfig
from vfil.teleop.collect import CollectionPlan
from vfil.teleop.operator import OperatorConfig


def _subparser(command: str) -> argparse.ArgumentParser:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[command]


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split(","))


def _cm(text: str) -> tuple[float, ...]:
    return tuple(round(float(v) / 100, 9) for v in text.split(","))


COLLECTION, EVALUATION, SELECTION = CollectionPlan(), EvaluationPlan(), SelectionConfig()
SCENE, NORMALIZATION = SceneConfig(), NormalizationConfig()
REPRODUCE, RUNTIME = ReproduceConfig(out=None), RuntimeConfig()  # type: ignore[arg-type]

CASES = [
    ("collect", "frequencies", _floats, COLLECTION.frequencies_hz),
    ("collect", "heights_cm", _cm, COLLECTION.heights_m),
    ("collect", "repeats", int, COLLECTION.repeats),
    ("collect", "seed", int, COLLECTION.seed),
    ("evaluate", "methods", lambda t: tuple(t.split(",")), EVALUATION.methods),
    ("evaluate", "labels", _floats, EVALUATION.labels_hz),
    ("evaluate", "heights_cm", _cm, EVALUATION.heights_m),
    ("evaluate", "trials", int, EVALUATION.trials),
    ("evaluate", "seed", int, EVALUATION.seed),
    ("evaluate", "eraser", str, SCENE.eraser_contact),
    ("evaluate", "interpolation", str, RUNTIME.interpolation),
    ("evaluate", "lead", str, RUNTIME.lead),
    ("evaluate", "velocity_reference", str, RUNTIME.velocity_reference),
    ("evaluate", "label_input", str, RUNTIME.label_input),
    ("evaluate", "adapt_lead", float, RUNTIME.adapt_lead),
    ("evaluate", "tempo_servo", float, RUNTIME.tempo_gain),
    ("evaluate", "tempo_limit", float, RUNTIME.tempo_limit),
    ("evaluate", "tempo_first_gain", float, RUNTIME.tempo_first_gain),
    ("evaluate", "offset_guard", float, RUNTIME.offset_guard),
    ("evaluate", "guard_scaling", str, RUNTIME.guard_scaling),
    ("evaluate", "guard_release", float, RUNTIME.guard_release_s),
    ("evaluate", "guard_release_scope", str, RUNTIME.guard_release_scope),
    ("sweep", "seed", int, EVALUATION.seed),
    ("select", "trials", int, SELECTION.trials),
    ("select", "probe_seed", int, SELECTION.probe_seed),
    ("select", "eval_seed", int, SELECTION.evaluation_seed),
    ("select", "duration", float, SELECTION.duration_s),
    ("reproduce", "preset", str, REPRODUCE.preset),
    ("reproduce", "seed", int, REPRODUCE.seed),
    ("reproduce", "trials", int, REPRODUCE.trials),
    ("reproduce", "train_seeds", int, REPRODUCE.train_seeds),
    ("reproduce", "operator_pace", str, REPRODUCE.operator_pace),
    ("collect", "operator_pace", str, OperatorConfig().pace),
    ("export", "base_frequency", float, NORMALIZATION.base_frequency_hz),
    ("export", "model_rate", float, NORMALIZATION.model_rate_hz),
    (
        "bilateral-demo",
        "board_height_cm",
        lambda v: round(v / 100, 9),
        SceneConfig().board_height_m,
    ),
]


@pytest.mark.parametrize(
    ("command", "dest", "convert", "expected"), CASES, ids=[f"{c}--{d}" for c, d, _, _ in CASES]
)
def test_cli_default_is_the_dataclass_default(command, dest, convert, expected) -> None:
    value = _subparser(command).get_default(dest)
    assert convert(value) == expected, (
        f"vfil {command} --{dest.replace('_', '-')} defaults to {value!r}, the config to "
        f"{expected!r}: change both, or take one from the other"
    )
