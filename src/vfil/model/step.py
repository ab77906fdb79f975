"""Fast single-step F2FL inference for the runtime: raw (22,) in, raw (42,) out, state kept.

Latency versus work. At batch 1 every layer is a matrix–vector product whose weights are read
once per step, so a step is bound by streaming the weights (8 × 200: ≈ 9.7 MB float32) from
cache. Half of those products, the recurrent half W_hh·h_{t−1} + b of every layer, depend only
on the previous step's state, so `prepare()` computes them right after a step, off the critical
path (the runtime has a whole model period, 17–120 ms, between steps); a prepared `step()` then
reads only the W_ih blocks (≈ 4.5 MB). prepare() moves work, it does not remove it: step +
prepare costs what a full step costs. Without prepare(), step() calls it itself, so both ways
run the same float operations on the same buffers and give bit-identical outputs (tested).

Measured with `python benchmarks/inference.py` (one thread; 2-core KVM Xeon, Sapphire Rapids,
2 MB L2 per core; numpy 2.4.6 / OpenBLAS 0.3.31, torch 2.13.0; another job was running on the
other core, so medians moved ±10 % between runs while ratios within a run held), median µs:

                                     8 × 200 (paper)         3 × 64 (quick)
                                     warm    L2 flushed      warm    L2 flushed
    prepared step (the latency)       208       235           14        52
    prepare() (moved off the path)    185       200            4.2      23
    step + prepare (the work)         389       437           18        64
    full step, no prepare()           388       434           18        65
    nn.LSTM, 1 step eager            1758      2077          241       473
    nn.LSTMCell loop                  583       825           86       277
    GEMV floor, W_ih only             159       170            2.8      19
    GEMV floor, all fused             334       365            4.6      24

"L2 flushed" (--flush-mb 32) writes 32 MiB before each timed call, as the rest of a control
period would; for the small model the warm numbers are optimistic. Against nn.LSTM (1e-5
required): max |Δ|/σ = 1.9e-8 (paper), 3.0e-8 (quick) over 256 steps.

How the step is fast:

- Weights are pre-extracted once, transposed (inputs × outputs, C order) so each GEMV is v @ M
  (OpenBLAS gemv_n): against M @ v, ≈ 9 vs 13 µs for an 800 × 200 product in L2, 1–3 % on the
  paper step (streamed from L3), 5–10 % on the quick one. The step's blocks [W_ih^T; r] of all
  layers lie back to back in one block, prepare()'s [b; W_hh^T] in another.
- prepare() writes r = [1 | h] @ [b; W_hh^T] into the last row of [W_ih^T; r], so the step's
  one GEMV [x | 1] @ [W_ih^T; r] per layer adds the recurrent half and the bias for free; the
  FC bias is a row of its matrix the same way.
- All operands live in one buffer [z | 1 | h_0 | 1 | h_1 | … | 1 | h_{L−1} | 1], so
  [z | 1], [h_{l−1} | 1] (step) and [1 | h_l] (prepare) are contiguous views and the new h_l
  is written in place (nothing is copied or allocated per layer).
- Gate rows are reordered to (i, f, o, g) and the i, f, o rows pre-scaled by ½ (exact in binary),
  so one tanh over all 4H gates, then ·½ and +½ on the first 3H, gives sigmoid(z) = ½·tanh(z/2)
  + ½; c_l is stored right after the g gates, so (i, f)·(g, c) is one call: 8 numpy calls per
  layer (≈ 0.25–0.5 µs each), none allocating. prepare() also snapshots (h, c) for the error
  path, so the step itself copies nothing.
- Errors: the input is checked before any work (the prepared part is untouched); a non-finite
  output restores (h, c) from the snapshot, from which r was computed, so r stays valid.
- Not thread-safe: call prepare() from the thread that calls step() (numpy releases the GIL in
  BLAS, so a concurrent prepare() would race with a step).
- Tried and dropped: float64 (twice the bytes, ≈ 2 × slower); float16/bfloat16 weights (would
  halve the bytes but miss the 1e-5 agreement with the float32 batch model); the same algorithm
  in preallocated torch tensors with torch.addmv (≈ 0.60–0.64 ms for the old full step at
  8 × 200: more per-call overhead than numpy ufuncs with out=); one batched np.matmul over the
  layers in prepare() (same time and bits as the loop of np.dot).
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


def _aligned_empty(shape: int | tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    """Returns an uninitialised C-contiguous array of `shape` starting on a 64-byte boundary."""
    n = math.prod((shape,) if isinstance(shape, int) else shape)
    raw = np.empty(n * dtype.itemsize + _ALIGN_BYTES, dtype=np.uint8)
    offset = (-raw.ctypes.data) % _ALIGN_BYTES
    return raw[offset : offset + n * dtype.itemsize].view(dtype).reshape(shape)


class StepPolicy:
    """Runs a trained F2FL one step at a time on raw (unscaled) vectors, keeping (h, c).

    The weights and scaler are copied at construction: later changes to the model do not
    reach the policy. Inference semantics (no dropout), on the CPU, in `dtype` arithmetic.
    For the lowest step latency call `prepare()` between steps (see the module docstring).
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
        # All matrices are stored transposed (inputs × outputs, C order): GEMV as v @ M.
        # Step: per layer [x | 1] @ [W_ih^T; r] with r = [1 | h] @ [b; W_hh^T] the recurrent
        # half, written by prepare() into the last row. The step reads only these blocks
        # (all layers back to back); prepare() reads only the [b; W_hh^T] blocks.
        widths = [n_in if layer == 0 else hid for layer in range(n_layers)]
        w_in_block = _aligned_empty(4 * hid * (sum(widths) + n_layers), dt)
        w_rec_block = _aligned_empty((n_layers, 1 + hid, 4 * hid), dt)
        w_in: list[np.ndarray] = []
        start = 0
        for layer, width in enumerate(widths):
            view = w_in_block[start : start + 4 * hid * (width + 1)].reshape(width + 1, 4 * hid)
            view[:width] = (params[f"lstm.weight_ih_l{layer}"][perm] * row_scale).T
            view[width] = 0.0  # r: filled by prepare()
            w_in.append(view)
            start += view.size
            bias = params[f"lstm.bias_ih_l{layer}"] + params[f"lstm.bias_hh_l{layer}"]
            fused = np.concatenate([bias[:, None], params[f"lstm.weight_hh_l{layer}"]], axis=1)
            w_rec_block[layer] = (fused[perm] * row_scale).T
        self._r = [w[-1] for w in w_in]  # (4H,) each: ½r_i, ½r_f, ½r_o, r_g
        # [h_{L−1} | 1] @ [W_fc^T; b_fc], then ·σ + μ in float64.
        self._w_fc = _aligned_empty((hid + 1, cfg.output_size), dt)
        self._w_fc[:hid] = params["fc.weight"].T
        self._w_fc[hid] = params["fc.bias"]
        self._out_std = scaler.output_std.astype(np.float64)
        self._out_mean = scaler.output_mean.astype(np.float64)
        self._in_mean = scaler.input_mean.copy()
        self._in_std = scaler.input_std.copy()

        # Operands in one buffer [z | 1 | h_0 | 1 | h_1 | … | 1 | h_{L−1} | 1] (z: scaled x),
        # so that [z | 1], [h_{l−1} | 1] (step) and [1 | h_l] (prepare) are contiguous views
        # and the new h_l is written in place (nothing is copied or allocated per layer).
        span = n_layers * (1 + hid)
        self._buf = _aligned_empty(n_in + span + 1, dt)
        self._z = self._buf[:n_in]
        rows = self._buf[n_in : n_in + span].reshape(n_layers, 1 + hid)  # [1 | h_l]
        self._ones = rows[:, 0]
        self._h = rows[:, 1:]  # (L, H) view of the state h
        # Row l of _g: the gates of layer l, then its cell state: [i | f | o | g | c_l] (5H,).
        self._g = _aligned_empty((n_layers, 5 * hid), dt)
        self._c = self._g[:, 4 * hid :]  # (L, H) view of the state c
        self._rec = list(zip(rows, w_rec_block, self._r, strict=True))  # for prepare()
        # prepare() snapshots (h, c) here: the state a failed step restores. _fresh: the r
        # rows and the snapshot were computed from the current (h, c).
        self._h_prev = np.empty((n_layers, hid), dtype=dt)
        self._c_prev = np.empty((n_layers, hid), dtype=dt)
        self._fresh = False
        self._t2 = t2 = np.empty(2 * hid, dtype=dt)
        self._t = np.empty(hid, dtype=dt)
        self._half = np.full(3 * hid, 0.5, dtype=dt)  # an array operand: cheaper than a scalar
        inputs = [self._buf[: n_in + 1]] + [
            self._buf[n_in + layer * (1 + hid) + 1 : n_in + (layer + 1) * (1 + hid) + 1]
            for layer in range(n_layers)
        ]  # [z | 1], [h_0 | 1], …, [h_{L−1} | 1] (the last one is the FC's)
        self._fc_in = inputs[-1]
        self._layers = [
            (
                w_in[layer],  # (n_in + 1 or H + 1, 4H)
                inputs[layer],  # [x | 1] or [h_{l−1} | 1], h_{l−1} already the new one
                g[: 4 * hid],  # i, f, o, g pre-activations, then activations
                g[: 3 * hid],  # i, f, o
                g[: 2 * hid],  # i, f
                g[3 * hid :],  # g, c: (i, f)·(g, c) = (i·g, f·c) in one call
                g[2 * hid : 3 * hid],  # o
                self._c[layer],
                self._h[layer],
            )
            for layer, g in enumerate(self._g)
        ]
        self._t2_halves = (t2[:hid], t2[hid:])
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

    @property
    def prepared(self) -> bool:
        """Whether the recurrent half of the next step is already computed (by prepare())."""
        return self._fresh

    def reset(self) -> None:
        """Zeros the LSTM state (h, c), as at the start of an episode."""
        self._buf.fill(0.0)
        self._ones[...] = 1.0
        self._buf[-1] = 1.0
        self._c.fill(0.0)
        self._fresh = False

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Returns copies of (h, c), each (num_layers, hidden_size)."""
        return self._h.copy(), self._c.copy()

    def set_state(self, h: np.ndarray, c: np.ndarray) -> None:
        """Sets (h, c), each (num_layers, hidden_size), e.g. from get_state or a batch run."""
        want = (self.config.num_layers, self.config.hidden_size)
        h, c = np.asarray(h), np.asarray(c)
        if h.shape != want or c.shape != want:
            raise ValueError(f"StepPolicy.set_state: h, c must be {want}, got {h.shape}, {c.shape}")
        if not (np.isfinite(h).all() and np.isfinite(c).all()):
            raise ValueError("StepPolicy.set_state: h and c must be finite")
        self._h[...] = h
        self._c[...] = c
        self._fresh = False

    def prepare(self) -> None:
        """Computes the next step's recurrent half W_hh·h + b (4H per layer) from the state.

        Idempotent and optional: step() calls it itself when the state changed since (a step,
        reset or set_state), with bit-identical results. Called between steps, it takes about
        half of a step's work off the step's critical path; it does not remove that work.
        """
        if self._fresh:
            return
        for operand, w_rec, r in self._rec:
            np.dot(operand, w_rec, out=r)  # [1 | h_l] @ [b; W_hh^T], into W_in's last row
        np.copyto(self._h_prev, self._h)
        np.copyto(self._c_prev, self._c)
        self._fresh = True

    def step(self, x: np.ndarray, *, prepare_next: bool = False) -> np.ndarray:
        """Returns the raw output (output_size,) float64 for raw input x (input_size,).

        With `prepare_next`, calls prepare() once the output is computed (same results, for
        callers that do not schedule it themselves). Raises ValueError on a wrong shape or a
        non-finite input or output; the state is then left as it was before the call (and a
        prepared recurrent half stays valid for it).
        """
        x64 = np.asarray(x, dtype=np.float64)
        if x64.shape != self._x64.shape:
            raise ValueError(
                f"StepPolicy.step: x must have shape {self._x64.shape} (raw, unscaled), "
                f"got {x64.shape}"
            )
        z = self._z
        np.subtract(x64, self._in_mean, out=self._x64)
        np.divide(self._x64, self._in_std, out=z, casting="same_kind")
        # z·z is finite iff every z is (NaN/inf propagate) and small enough to square
        # (|z| < 1.8e19 scaler stds in float32): one cheap call guards the whole network.
        if not math.isfinite(np.dot(z, z)):
            self._refuse_input(x64, z)
        if not self._fresh:
            self.prepare()

        dot, tanh, mul, add = np.dot, np.tanh, np.multiply, np.add
        t, t2 = self._t, self._t2
        t_ig, t_fc = self._t2_halves
        half = self._half
        for w_in, operand, gates, ifo, i_f, g_c, o_g, c, h in self._layers:
            dot(operand, w_in, out=gates)  # ½z_i, ½z_f, ½z_o, z_g: input half + r
            tanh(gates, out=gates)
            mul(ifo, half, out=ifo)
            add(ifo, half, out=ifo)  # i, f, o = sigmoid(z)
            mul(i_f, g_c, out=t2)  # i·g, f·c
            add(t_ig, t_fc, out=c)  # c ← f·c + i·g
            tanh(c, out=t)
            mul(o_g, t, out=h)  # h ← o·tanh(c): the next layer's input, in place
        y, y64 = self._y, self._y64
        dot(self._fc_in, self._w_fc, out=y)
        mul(y, self._out_std, out=y64)
        add(y64, self._out_mean, out=y64)
        if not math.isfinite(y64.dot(y64)) and not np.isfinite(y64).all():
            # The snapshot is the state the r rows were computed from: they stay valid.
            np.copyto(self._h, self._h_prev)
            np.copyto(self._c, self._c_prev)
            bad = np.flatnonzero(~np.isfinite(y64)).tolist()
            raise ValueError(
                f"StepPolicy.step: model output is non-finite at channels {bad} (weights too "
                f"large for {self.dtype}?); state kept"
            )
        self._fresh = False
        out = y64.copy()
        if prepare_next:
            self.prepare()
        return out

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
