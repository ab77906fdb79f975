"""The runtime's step function against the batch model on a recorded (teleoperated) episode."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from vfil.model import F2FL, ModelConfig, StepPolicy
from vfil.teleop.demonstration import CollectionConfig, DemonstrationSpec, simulate_demonstration
from vfil.train import build_sequences, fit_scaler


def test_step_policy_matches_the_batch_model_on_a_recorded_demonstration() -> None:
    config = CollectionConfig()
    short = replace(config, operator=replace(config.operator, trial_s=8.0))
    episode = simulate_demonstration(DemonstrationSpec(0.8, 0.10, seed=21), short)
    sequences = build_sequences(episode, "vfil", demo=0)
    scaler = fit_scaler(sequences)
    torch.manual_seed(0)
    model = F2FL(ModelConfig.preset("quick")).eval()
    sequence = sequences[3]  # one offset-episode: real θ, ω (normalized), τ and the label
    with torch.no_grad():
        x = torch.as_tensor(scaler.transform_input(sequence.inputs), dtype=torch.float32)
        batch, _ = model(x[None])
    expected = scaler.inverse_transform_output(batch[0].double().numpy())
    policy = StepPolicy(model, scaler)
    stepped = np.array([policy.step(row) for row in sequence.inputs])
    scale = scaler.output_std
    assert len(sequence.inputs) > 200
    assert np.max(np.abs(stepped - expected) / scale) < 1e-5
