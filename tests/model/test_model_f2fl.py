"""F2FL: shapes, state carrying and input checks."""

from __future__ import annotations

import pytest
import torch

from vfil.model import F2FL, ModelConfig

SMOKE = ModelConfig.preset("smoke")


@pytest.mark.parametrize("name", ["smoke", "quick"])
def test_forward_shapes(name: str) -> None:
    cfg = ModelConfig.preset(name)
    model = F2FL(cfg)
    y, (h, c) = model(torch.randn(3, 5, 22))
    assert y.shape == (3, 5, 42)
    assert h.shape == c.shape == (cfg.num_layers, 3, cfg.hidden_size)


def test_paper_model_is_eight_lstm_layers_of_200_and_one_fc() -> None:
    model = F2FL(ModelConfig.preset("paper"))
    assert isinstance(model.lstm, torch.nn.LSTM)
    assert (model.lstm.num_layers, model.lstm.hidden_size, model.lstm.batch_first) == (8, 200, True)
    assert (model.fc.in_features, model.fc.out_features) == (200, 42)


def test_state_carries_across_calls() -> None:
    model = F2FL(SMOKE).eval()
    x = torch.randn(2, 12, 22)
    y_full, state_full = model(x)
    y_a, state = model(x[:, :7])
    y_b, state = model(x[:, 7:], state)
    torch.testing.assert_close(torch.cat([y_a, y_b], dim=1), y_full)
    torch.testing.assert_close(state[0], state_full[0])
    # Without the state the second half is different: the state matters.
    y_b_fresh, _ = model(x[:, 7:])
    assert not torch.allclose(y_b_fresh, y_b)


def test_initial_state_equals_none() -> None:
    model = F2FL(SMOKE).eval()
    x = torch.randn(2, 4, 22)
    torch.testing.assert_close(model(x, model.initial_state(2))[0], model(x)[0])


@pytest.mark.parametrize(
    "shape", [(5, 22), (2, 5, 21), (2, 5, 23), (1, 2, 5, 22), (0, 5, 22), (2, 0, 22)]
)
def test_wrong_input_shape_is_refused(shape: tuple[int, ...]) -> None:
    with pytest.raises(ValueError, match=r"x must have shape \(B, T, 22\)"):
        F2FL(SMOKE)(torch.zeros(shape))


def test_non_tensor_and_integer_inputs_are_refused() -> None:
    model = F2FL(SMOKE)
    with pytest.raises(TypeError, match=r"torch\.Tensor"):
        model([[0.0] * 22])  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="floating point"):
        model(torch.zeros(1, 2, 22, dtype=torch.int64))


def test_wrong_state_shape_is_refused() -> None:
    model = F2FL(SMOKE)
    h = torch.zeros(1, 2, 8)
    with pytest.raises(ValueError, match=r"state c must have shape \(1, 2, 8\)"):
        model(torch.zeros(2, 3, 22), (h, torch.zeros(1, 3, 8)))
    with pytest.raises(ValueError, match="pair"):
        model(torch.zeros(2, 3, 22), (h,))  # type: ignore[arg-type]
