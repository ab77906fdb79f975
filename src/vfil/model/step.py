"""Fast single-step F2FL inference for the runtime: raw (22,) in, raw (42,) out, state kept.

How it is fast (batch 1, one thread; `python benchmarks/inference.py` measures all of this):

- Batch 1 makes every layer a matrix–vector product whose weights are read once per step, so a
  step is bound by streaming the weights (8 × 200: ≈ 9.7 MB float32) from cache. On the 2-core
  dev machine the L GEMVs alone take 0.36–0.39 ms (≈ 26 GB/s, one core); this step takes
  0.43–0.46 ms median, ≈ 1.2 × that floor, against nn.LSTM one step ≈ 2.0–2.2 ms (4.7 × slower)
  and a loop of nn.LSTMCell ≈ 0.74–0.79 ms. For 3 × 64: ≈ 20 µs against ≈ 305 µs.
- Weights are pre-extracted once into one contiguous float32 block; per layer one GEMV of
  [W_ih | b | W_hh] @ [x; 1; h] gives all four gates, bias included (no separate add).
- All activations live in one preallocated buffer laid out [x | 1 | h_0 | 1 | h_1 | … | h_{L−1}],
  so layer l's GEMV operand [h_{l−1}; 1; h_l] is a contiguous view and the new h_l is written
  in place (nothing is copied or allocated per layer).
- Gate rows are reordered to (i, f, o, g) and the i, f, o rows pre-scaled by ½ (exact in binary),
  so one tanh over all 4H gates, then ·½ and +½ on the first 3H, gives sigmoid(z) = ½·tanh(z/2)
  + ½ for i, f, o: 8 ufunc calls per layer in all, none allocating.
- numpy ufuncs with `out=` (≈ 0.3 µs each) beat the same algorithm in preallocated torch
  tensors with torch.addmv and in-place ops (≈ 0.60–0.64 ms for 8 × 200, ≈ 54 µs for 3 × 64);
  np.dot (OpenBLAS) and torch.mv (MKL) GEMVs alone measured the same. At these sizes OpenBLAS
  runs the GEMV on one thread (process CPU time = wall time).
- Tried and dropped: float64 (twice the bytes, ≈ 2 × slower); all W_hh·h products first, back to
  back, then the W_ih·x ones (more calls, no faster); float16/bfloat16 weights (would halve the
  bytes but miss the 1e-5 agreement with the float32 batch model).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from vfil.model.checkpoint import load_checkpoint
from vfil.model.config import ModelConfig
from vfil.model.f2fl import F2FL
from vfil.model.scaling import ChannelScaler

_ALIGN_BYTES = 64


def _aligned_empty(n: int, dtype: np.dtype) -> np.ndarray:
    """Returns an uninitialised 1-D array of n elements starting on a 64-byte boundary."""
    itemsize = dtype.itemsize
    raw = np.empty(n * itemsize + _ALIGN_BYTES, dtype=np.uint8)
    offset = (-raw.ctypes.data) % _ALIGN_BYTES
    return raw[offset : offset + n * itemsize].view(dtype)


class StepPolicy:
    """Runs a trained F2FL one step at a time on raw (unscaled) vectors, keeping (h, c).

    The weights and scaler are copied at construction: later changes to the model do not
    reach the policy. Inference semantics (no dropout), on the CPU, in `dtype` arithmetic.
    """

    def __init__(
        self, model: F2FL, scaler: ChannelScaler, dtype: type[np.floating] = np.float32
    ) -> None:
        """Extracts the weights of `model` and the statistics of `scaler` into numpy buffers."""
        if not isinstance(model, F2FL):
            raise TypeError(f"StepPolicy needs an F2FL model, got {type(model).__name__}")
        cfg: ModelConfig = model.config
        if (scaler.input_size, scaler.output_size) != (cfg.input_size, cfg.output_size):
            raise ValueError(
                f"StepPolicy: scaler has {scaler.input_size} inputs / {scaler.output_size} "
                f"outputs but the model config has {cfg.input_size} / {cfg.output_size}"
            )
        dt = np.dtype(dtype)
        if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
            raise ValueError(f"StepPolicy dtype must be float32 or float64, got {dt}")
        self.config = cfg
        self.dtype = dt
        params = {
            k: v.detach().cpu().to(torch.float64).numpy() for k, v in model.named_parameters()
        }
        for name, value in params.items():
            if not np.isfinite(value).all():
                raise ValueError(f"StepPolicy: model parameter {name!r} has non-finite values")

        n_in, hid, n_layers = cfg.input_size, cfg.hidden_size, cfg.num_layers
        # Gate rows (i, f, g, o) in nn.LSTM → (i, f, o, g); ½ on i, f, o for the tanh sigmoid.
        perm = np.r_[0 : 2 * hid, 3 * hid : 4 * hid, 2 * hid : 3 * hid]
        row_scale = np.r_[np.full(3 * hid, 0.5), np.ones(hid)][:, None]
        widths = [(n_in if layer == 0 else hid) + 1 + hid for layer in range(n_layers)]
        block = _aligned_empty(4 * hid * sum(widths), dt)
        self._weights: list[np.ndarray] = []
        start = 0
        for layer, width in enumerate(widths):
            w_ih = params[f"lstm.weight_ih_l{layer}"]
            w_hh = params[f"lstm.weight_hh_l{layer}"]
            bias = params[f"lstm.bias_ih_l{layer}"] + params[f"lstm.bias_hh_l{layer}"]
            fused = np.concatenate([w_ih, bias[:, None], w_hh], axis=1)[perm] * row_scale
            view = block[start : start + 4 * hid * width].reshape(4 * hid, width)
            view[...] = fused
            self._weights.append(view)
            start += 4 * hid * width
        self._w_fc = np.ascontiguousarray(params["fc.weight"], dtype=dt)
        self._b_fc = np.ascontiguousarray(params["fc.bias"], dtype=dt)

        self._in_mean = scaler.input_mean.copy()
        self._in_std = scaler.input_std.copy()
        self._out_mean = scaler.output_mean.copy()
        self._out_std = scaler.output_std.copy()

        # Activations [x | 1 | h_0 | 1 | h_1 | … | h_{L−1}]; ones at n_in + l·(hid + 1).
        self._buf = np.zeros(n_in + n_layers * (hid + 1), dtype=dt)
        self._ones = [n_in + layer * (hid + 1) for layer in range(n_layers)]
        self._c = np.zeros((n_layers, hid), dtype=dt)
        self._buf_backup = np.empty_like(self._buf)
        self._c_backup = np.empty_like(self._c)
        self._x = self._buf[:n_in]
        self._h = [self._buf[o + 1 : o + 1 + hid] for o in self._ones]
        windows = [self._buf[0 : n_in + 1 + hid]] + [
            self._buf[self._ones[layer] - hid : self._ones[layer] + 1 + hid]
            for layer in range(1, n_layers)
        ]
        self._layers = list(zip(self._weights, windows, self._c, self._h, strict=True))
        self._gates = gates = np.empty(4 * hid, dtype=dt)
        self._gate_views = (  # ifo (3H,), then i, f, o, g (H,) each
            gates[: 3 * hid],
            gates[:hid],
            gates[hid : 2 * hid],
            gates[2 * hid : 3 * hid],
            gates[3 * hid :],
        )
        self._tmp = np.empty(hid, dtype=dt)
        self._half = np.full(3 * hid, 0.5, dtype=dt)  # an array operand: cheaper than a scalar
        self._x64 = np.empty(n_in, dtype=np.float64)
        self._y = np.empty(cfg.output_size, dtype=dt)
        self._y64 = np.empty(cfg.output_size, dtype=np.float64)
        self.reset()

    @classmethod
    def from_checkpoint(
        cls, path: str | Path, expected_config: ModelConfig | None = None
    ) -> StepPolicy:
        """Loads a checkpoint directory (see checkpoint.py) and builds its policy."""
        ckpt = load_checkpoint(path, expected_config=expected_config)
        return cls(ckpt.model, ckpt.scaler)

    def reset(self) -> None:
        """Zeros the LSTM state (h, c), as at the start of an episode."""
        self._buf.fill(0.0)
        self._buf[self._ones] = 1.0
        self._c.fill(0.0)

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Returns copies of (h, c), each (num_layers, hidden_size)."""
        return np.stack(self._h), self._c.copy()

    def set_state(self, h: np.ndarray, c: np.ndarray) -> None:
        """Sets (h, c), each (num_layers, hidden_size), e.g. from get_state or a batch run."""
        want = (self.config.num_layers, self.config.hidden_size)
        h, c = np.asarray(h), np.asarray(c)
        if h.shape != want or c.shape != want:
            raise ValueError(f"StepPolicy.set_state: h, c must be {want}, got {h.shape}, {c.shape}")
        if not (np.isfinite(h).all() and np.isfinite(c).all()):
            raise ValueError("StepPolicy.set_state: h and c must be finite")
        for layer, h_view in enumerate(self._h):
            h_view[...] = h[layer]
        self._c[...] = c

    def step(self, x: np.ndarray) -> np.ndarray:
        """Returns the raw output (output_size,) float64 for raw input x (input_size,).

        Raises ValueError on a wrong shape or a non-finite input or output; the state is then
        left as it was before the call.
        """
        x64 = np.asarray(x, dtype=np.float64)
        if x64.shape != self._x64.shape:
            raise ValueError(
                f"StepPolicy.step: x must have shape {self._x64.shape} (raw, unscaled), "
                f"got {x64.shape}"
            )
        z = self._x  # the scaled input, written into the first layer's operand (not state)
        np.subtract(x64, self._in_mean, out=self._x64)
        np.divide(self._x64, self._in_std, out=z, casting="same_kind")
        # z·z is finite iff every z is (NaN/inf propagate) and small enough to square
        # (|z| < 1.8e19 scaler stds in float32): one cheap call guards the whole network.
        if not math.isfinite(np.dot(z, z)):
            self._refuse_input(x64, z)
        np.copyto(self._buf_backup, self._buf)
        np.copyto(self._c_backup, self._c)

        dot, tanh, mul, add = np.dot, np.tanh, np.multiply, np.add
        gates, tmp = self._gates, self._tmp
        ifo, i_g, f_g, o_g, g_g = self._gate_views
        half = self._half
        for weight, window, c, h in self._layers:
            dot(weight, window, out=gates)  # ½z_i, ½z_f, ½z_o, z_g (bias included)
            tanh(gates, out=gates)
            mul(ifo, half, out=ifo)
            add(ifo, half, out=ifo)  # i, f, o = sigmoid(z)
            mul(c, f_g, out=c)
            mul(i_g, g_g, out=tmp)
            add(c, tmp, out=c)  # c ← f·c + i·g
            tanh(c, out=tmp)
            mul(o_g, tmp, out=h)  # h ← o·tanh(c), in place in the next layer's operand
        y, y64 = self._y, self._y64
        dot(self._w_fc, self._h[-1], out=y)
        add(y, self._b_fc, out=y)
        mul(y, self._out_std, out=y64)
        add(y64, self._out_mean, out=y64)
        if not math.isfinite(y64.dot(y64)) and not np.isfinite(y64).all():
            np.copyto(self._buf, self._buf_backup)
            np.copyto(self._c, self._c_backup)
            bad = np.flatnonzero(~np.isfinite(y64)).tolist()
            raise ValueError(
                f"StepPolicy.step: model output is non-finite at channels {bad} (weights too "
                f"large for {self.dtype}?); state kept"
            )
        return y64.copy()

    def _refuse_input(self, x64: np.ndarray, z: np.ndarray) -> None:
        """Raises ValueError naming the non-finite or out-of-range input channels."""
        bad = np.flatnonzero(~np.isfinite(x64)).tolist()
        if bad:
            raise ValueError(f"StepPolicy.step: non-finite input at channels {bad}; state kept")
        with np.errstate(over="ignore"):
            far = np.flatnonzero(~np.isfinite(z * z)).tolist()
        raise ValueError(
            f"StepPolicy.step: input at channels {far} is out of range (raw {x64[far].tolist()}"
            f", too many scaler stds for {self.dtype}); state kept"
        )

    def run(self, xs: np.ndarray) -> np.ndarray:
        """Returns step() applied to each row of raw xs (T, input_size): (T, output_size)."""
        xs = np.asarray(xs, dtype=np.float64)
        if xs.ndim != 2:
            raise ValueError(
                f"StepPolicy.run: xs must be (T, {self.config.input_size}), got {xs.shape}"
            )
        return (
            np.stack([self.step(row) for row in xs])
            if len(xs)
            else np.empty((0, self.config.output_size))
        )
