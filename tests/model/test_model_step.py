"""StepPolicy: equals the batch model step by step, keeps state, refuses non-finite values."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from model_testing import batch_reference, make_model, make_scaler, raw_inputs

from vfil.model import F2FL, ChannelScaler, ModelConfig, StepPolicy, save_checkpoint

TOL = 1e-5  # in scaled output units (raw error / output std)


def _scaled_error(a: np.ndarray, b: np.ndarray, scaler: ChannelScaler) -> float:
    return float(np.max(np.abs(a - b) / scaler.output_std))


@pytest.mark.parametrize(
    ("name", "steps", "gain"),
    [
        ("smoke", 300, 1.0),
        ("smoke", 300, 3.0),
        ("quick", 500, 1.0),
        ("quick", 500, 2.0),
        ("paper", 200, 2.0),
    ],
)
def test_step_matches_batch_forward(name: str, steps: int, gain: float) -> None:
    cfg = ModelConfig.preset(name)
    model, scaler = make_model(cfg, seed=1, gain=gain), make_scaler(cfg)
    xs = raw_inputs(scaler, steps)
    reference = batch_reference(model, scaler, xs)
    policy = StepPolicy(model, scaler)
    out = policy.run(xs)
    assert out.shape == (steps, 42) and out.dtype == np.float64
    assert _scaled_error(out, reference, scaler) <= TOL
    # The model really depends on its input and its state, so the check above has teeth.
    assert np.std(reference[:, 0]) > 1e-3 * scaler.output_std[0]
    policy.reset()
    shuffled = policy.run(xs[::-1])[::-1]
    assert _scaled_error(shuffled, reference, scaler) > 100 * TOL


def test_float64_policy_matches_float64_batch_in_a_chaotic_regime() -> None:
    cfg = ModelConfig.preset("quick")
    model = make_model(cfg, seed=2, gain=5.0).double()
    scaler = make_scaler(cfg)
    xs = raw_inputs(scaler, 400)
    reference = batch_reference(model, scaler, xs)
    out = StepPolicy(model, scaler, dtype=np.float64).run(xs)
    assert _scaled_error(out, reference, scaler) <= 1e-10


def test_reset_and_state_round_trip() -> None:
    cfg = ModelConfig.preset("quick")
    model, scaler = make_model(cfg, gain=2.0), make_scaler(cfg)
    xs = raw_inputs(scaler, 80)
    policy = StepPolicy(model, scaler)
    first = policy.run(xs)
    policy.reset()
    np.testing.assert_array_equal(policy.run(xs), first)
    # Continue from the batch model's state after 50 steps: equals the uninterrupted run.
    with torch.inference_mode():
        _, (h, c) = model(torch.from_numpy(scaler.transform_input(xs[:50])).float()[None])
    policy.set_state(h[:, 0].numpy(), c[:, 0].numpy())
    assert _scaled_error(policy.run(xs[50:]), first[50:], scaler) <= TOL
    h_now, c_now = policy.get_state()
    assert h_now.shape == c_now.shape == (cfg.num_layers, cfg.hidden_size)
    with pytest.raises(ValueError, match=r"h, c must be \(3, 64\)"):
        policy.set_state(h_now[:1], c_now)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input_raises_and_keeps_state(bad: float) -> None:
    cfg = ModelConfig.preset("smoke")
    model, scaler = make_model(cfg), make_scaler(cfg)
    xs = raw_inputs(scaler, 20)
    policy = StepPolicy(model, scaler)
    expected = policy.run(xs)
    policy.reset()
    policy.run(xs[:10])
    h, c = policy.get_state()
    x = xs[10].copy()
    x[[3, 21]] = bad
    with pytest.raises(ValueError, match=r"non-finite input at channels \[3, 21\]"):
        policy.step(x)
    h2, c2 = policy.get_state()
    np.testing.assert_array_equal(h2, h)
    np.testing.assert_array_equal(c2, c)
    np.testing.assert_array_equal(policy.run(xs[10:]), expected[10:])


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_out_of_range_input_raises_and_keeps_state() -> None:
    cfg = ModelConfig.preset("smoke")
    model, scaler = make_model(cfg), make_scaler(cfg)
    xs = raw_inputs(scaler, 8)
    policy = StepPolicy(model, scaler)
    policy.run(xs[:4])
    h, c = policy.get_state()
    huge = xs[4].copy()
    huge[5] = 1e300  # finite as float64, not as a float32 network input
    with pytest.raises(ValueError, match=r"input at channels \[5\] is out of range"):
        policy.step(huge)
    np.testing.assert_array_equal(policy.get_state()[0], h)
    np.testing.assert_array_equal(policy.get_state()[1], c)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_non_finite_output_raises_and_keeps_state() -> None:
    cfg = ModelConfig.preset("smoke")
    model, scaler = make_model(cfg), make_scaler(cfg)
    hid = cfg.hidden_size
    with torch.no_grad():  # saturate i, g, o at 1 and f at 0: h = tanh(1) > 0 for any input
        model.lstm.bias_ih_l0[:] = 50.0
        model.lstm.bias_ih_l0[hid : 2 * hid] = -50.0
        model.fc.weight[7] = 3e38  # finite, but Σ 3e38·h overflows float32
    policy = StepPolicy(model, scaler)
    rng = np.random.default_rng(0)
    h = rng.uniform(-1, 1, (1, hid))
    c = rng.uniform(-2, 2, (1, hid))
    policy.set_state(h, c)
    with pytest.raises(ValueError, match=r"model output is non-finite at channels \[7\]"):
        policy.step(raw_inputs(scaler, 1)[0])
    h2, c2 = policy.get_state()
    np.testing.assert_array_equal(h2, h.astype(np.float32))
    np.testing.assert_array_equal(c2, c.astype(np.float32))


def test_non_finite_weights_are_refused() -> None:
    cfg = ModelConfig.preset("smoke")
    model, scaler = make_model(cfg), make_scaler(cfg)
    with torch.no_grad():
        model.lstm.weight_hh_l0[2, 3] = float("nan")
    with pytest.raises(ValueError, match=r"'lstm\.weight_hh_l0' has non-finite"):
        StepPolicy(model, scaler)


def test_weights_are_snapshotted() -> None:
    cfg = ModelConfig.preset("smoke")
    model, scaler = make_model(cfg), make_scaler(cfg)
    xs = raw_inputs(scaler, 5)
    policy = StepPolicy(model, scaler)
    before = policy.run(xs)
    with torch.no_grad():
        model.fc.bias.add_(1.0)
    policy.reset()
    np.testing.assert_array_equal(policy.run(xs), before)
    assert StepPolicy(model, scaler).run(xs)[0, 0] != before[0, 0]


def test_bad_arguments_are_refused() -> None:
    cfg = ModelConfig.preset("smoke")
    model, scaler = make_model(cfg), make_scaler(cfg)
    policy = StepPolicy(model, scaler)
    for shape in [(21,), (1, 22), (22, 1), ()]:
        with pytest.raises(ValueError, match=r"x must have shape \(22,\)"):
            policy.step(np.zeros(shape))
    with pytest.raises(ValueError, match="float32 or float64"):
        StepPolicy(model, scaler, dtype=np.float16)
    with pytest.raises(TypeError, match="F2FL"):
        StepPolicy(torch.nn.LSTM(22, 8), scaler)  # type: ignore[arg-type]
    other = make_scaler(ModelConfig(num_layers=1, hidden_size=8, output_size=21))
    with pytest.raises(ValueError, match="21 outputs"):
        StepPolicy(model, other)
    assert policy.step(list(raw_inputs(scaler, 1)[0])).shape == (42,)  # lists are fine


def test_from_checkpoint(tmp_path: Path) -> None:
    cfg = ModelConfig.preset("quick")
    model, scaler = make_model(cfg, gain=2.0), make_scaler(cfg)
    save_checkpoint(tmp_path, model, scaler, {"method": "cfil"})
    xs = raw_inputs(scaler, 40)
    loaded = StepPolicy.from_checkpoint(tmp_path, expected_config=cfg)
    np.testing.assert_array_equal(loaded.run(xs), StepPolicy(model, scaler).run(xs))


def test_trained_model_in_train_mode_still_steps_deterministically() -> None:
    cfg = ModelConfig(num_layers=2, hidden_size=16, dropout=0.5)
    model = F2FL(cfg).train()
    scaler = make_scaler(cfg)
    xs = raw_inputs(scaler, 30)
    out = StepPolicy(model, scaler).run(xs)
    assert _scaled_error(out, batch_reference(model.eval(), scaler, xs), scaler) <= TOL
