"""Helpers for the model tests (imported by name; not a conftest, so no name clashes)."""

from __future__ import annotations

import numpy as np
import torch

from vfil.model import F2FL, ChannelScaler, ModelConfig


def make_model(config: ModelConfig, seed: int = 0, gain: float = 1.0) -> F2FL:
    """Returns a seeded F2FL in eval mode; LSTM weights × `gain` to reach saturated gates."""
    torch.manual_seed(seed)
    model = F2FL(config).eval()
    if gain != 1.0:
        with torch.no_grad():
            for p in model.lstm.parameters():
                p.mul_(gain)
    return model


def make_scaler(config: ModelConfig, seed: int = 0) -> ChannelScaler:
    """Returns a scaler fitted on random data with channel means/stds far from 0 and 1."""
    rng = np.random.default_rng(seed)
    in_scale = rng.uniform(0.01, 20.0, config.input_size)
    out_scale = rng.uniform(0.01, 20.0, config.output_size)
    xs = rng.normal(rng.normal(0, 5, config.input_size), in_scale, (400, config.input_size))
    ys = rng.normal(rng.normal(0, 5, config.output_size), out_scale, (400, config.output_size))
    return ChannelScaler.fit(xs, ys)


def raw_inputs(scaler: ChannelScaler, steps: int, seed: int = 1, spread: float = 2.0) -> np.ndarray:
    """Returns raw inputs (steps, input_size) around the scaler's statistics."""
    rng = np.random.default_rng(seed)
    z = rng.normal(0.0, spread, (steps, scaler.input_size))
    return z * scaler.input_std + scaler.input_mean


def batch_reference(model: F2FL, scaler: ChannelScaler, xs: np.ndarray) -> np.ndarray:
    """Returns raw outputs (T, output_size) of the batch model run over raw xs (T, input_size)."""
    dtype = next(model.parameters()).dtype
    with torch.inference_mode():
        x = torch.from_numpy(scaler.transform_input(xs)).to(dtype)[None]
        y, _ = model(x)
    return scaler.inverse_transform_output(y[0].double().numpy())
