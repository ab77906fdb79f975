"""Single-step F2FL latency: StepPolicy vs nn.LSTM one step at a time vs a loop of LSTMCell.

Usage: python benchmarks/inference.py [--threads 1] [--repeats 2000] [--sizes paper quick]

Every variant runs batch 1, one step per call, with state carried, on the same random weights
and inputs, interleaved in rounds so that machine noise hits them alike. StepPolicy's time
includes scaling raw input, the finite checks and unscaling the output; the torch baselines
time only the network (plus tensor wrapping). Two reference rows help read the numbers:
"torch addmv" is StepPolicy's algorithm written with preallocated torch tensors, and
"GEMV floor" is the L matrix–vector products alone, which at batch 1 bound any implementation.
"""

from __future__ import annotations

import argparse
import os
import sys


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Returns the command-line options."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1, help="torch/BLAS threads (default 1)")
    p.add_argument("--repeats", type=int, default=2000, help="timed steps per variant and size")
    p.add_argument("--rounds", type=int, default=5, help="interleaved rounds (default 5)")
    p.add_argument("--sizes", nargs="+", default=["paper", "quick"], help="ModelConfig presets")
    args = p.parse_args(argv)
    if args.threads < 1 or args.repeats < args.rounds or args.rounds < 1:
        p.error("need --threads ≥ 1, --rounds ≥ 1 and --repeats ≥ --rounds")
    return args


if __name__ == "__main__":
    # BLAS thread pools read these once, at import: set them before numpy and torch load.
    _threads = str(parse_args().threads)
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[_var] = _threads

import gc  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from vfil.model import F2FL, ChannelScaler, ModelConfig, StepPolicy  # noqa: E402

StepFn = Callable[[np.ndarray], np.ndarray]


def cpu_name() -> str:
    """Returns the CPU model name (Linux /proc/cpuinfo), or platform.processor()."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def make_nn_lstm_step(model: F2FL, scaler: ChannelScaler) -> StepFn:
    """Returns a step: nn.LSTM on a (1, 1, 22) tensor with (h, c) carried, then the FC."""
    state: list[tuple[torch.Tensor, torch.Tensor] | None] = [None]
    lstm, fc = model.lstm, model.fc

    def step(x: np.ndarray) -> np.ndarray:
        z = torch.from_numpy(scaler.transform_input(x).astype(np.float32)).view(1, 1, -1)
        with torch.inference_mode():
            out, state[0] = lstm(z, state[0])
            y = fc(out).view(-1).numpy()
        return scaler.inverse_transform_output(y.astype(np.float64))

    return step


def make_lstm_cell_step(model: F2FL, scaler: ChannelScaler) -> StepFn:
    """Returns a step: a Python loop over nn.LSTMCell layers sharing the model's weights."""
    cfg = model.config
    cells = []
    for layer in range(cfg.num_layers):
        cell = torch.nn.LSTMCell(cfg.input_size if layer == 0 else cfg.hidden_size, cfg.hidden_size)
        with torch.no_grad():
            for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
                getattr(cell, name).copy_(getattr(model.lstm, f"{name}_l{layer}"))
        cells.append(cell.eval())
    zeros = torch.zeros(1, cfg.hidden_size)
    states = [(zeros.clone(), zeros.clone()) for _ in cells]
    fc = model.fc

    def step(x: np.ndarray) -> np.ndarray:
        h = torch.from_numpy(scaler.transform_input(x).astype(np.float32)).view(1, -1)
        with torch.inference_mode():
            for k, cell in enumerate(cells):
                states[k] = cell(h, states[k])
                h = states[k][0]
            y = fc(h).view(-1).numpy()
        return scaler.inverse_transform_output(y.astype(np.float64))

    return step


def make_torch_addmv_step(model: F2FL, scaler: ChannelScaler) -> StepFn:
    """Returns StepPolicy's algorithm in preallocated torch tensors: addmv + in-place ops."""
    cfg = model.config
    hid, n_in, n_layers = cfg.hidden_size, cfg.input_size, cfg.num_layers
    perm = torch.cat(
        [torch.arange(0, 2 * hid), torch.arange(3 * hid, 4 * hid), torch.arange(2 * hid, 3 * hid)]
    )
    half = torch.cat([torch.full((3 * hid,), 0.5), torch.ones(hid)])[:, None]
    weights, biases = [], []
    for layer in range(n_layers):
        w = torch.cat(
            [
                getattr(model.lstm, f"weight_ih_l{layer}"),
                getattr(model.lstm, f"weight_hh_l{layer}"),
            ],
            1,
        )
        b = getattr(model.lstm, f"bias_ih_l{layer}") + getattr(model.lstm, f"bias_hh_l{layer}")
        weights.append((w[perm] * half).detach().contiguous())
        biases.append((b[perm] * half[:, 0]).detach().contiguous())
    buf = torch.zeros(n_in + n_layers * hid)
    c_all = torch.zeros(n_layers, hid)
    gates, tmp = torch.empty(4 * hid), torch.empty(hid)
    hs = [buf[n_in + k * hid : n_in + (k + 1) * hid] for k in range(n_layers)]
    wins = [buf[0 : n_in + hid]] + [
        buf[n_in + (k - 1) * hid : n_in + (k + 1) * hid] for k in range(1, n_layers)
    ]
    layers = list(zip(weights, biases, wins, c_all, hs, strict=True))
    ifo, i_g, f_g, o_g, g_g = (
        gates[: 3 * hid],
        gates[:hid],
        gates[hid : 2 * hid],
        gates[2 * hid : 3 * hid],
        gates[3 * hid :],
    )
    w_fc, b_fc = model.fc.weight.detach().clone(), model.fc.bias.detach().clone()
    y = torch.empty(cfg.output_size)
    x_view = buf[:n_in]

    def step(x: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            x_view.copy_(torch.from_numpy(scaler.transform_input(x)))
            for w, b, win, c, h in layers:
                torch.addmv(b, w, win, out=gates)
                gates.tanh_()
                ifo.mul_(0.5).add_(0.5)
                c.mul_(f_g).addcmul_(i_g, g_g)
                torch.tanh(c, out=tmp)
                torch.mul(o_g, tmp, out=h)
            torch.addmv(b_fc, w_fc, hs[-1], out=y)
        return scaler.inverse_transform_output(y.numpy().astype(np.float64))

    return step


def make_gemv_floor(config: ModelConfig) -> StepFn:
    """Returns a step doing only the per-layer fused GEMVs (float32, one contiguous block)."""
    hid = config.hidden_size
    widths = [(config.input_size if k == 0 else hid) + 1 + hid for k in range(config.num_layers)]
    rng = np.random.default_rng(0)
    block = rng.standard_normal(4 * hid * sum(widths)).astype(np.float32)
    mats, start = [], 0
    for w in widths:
        mats.append(block[start : start + 4 * hid * w].reshape(4 * hid, w))
        start += 4 * hid * w
    vecs = [rng.standard_normal(w).astype(np.float32) for w in widths]
    out = np.empty(4 * hid, dtype=np.float32)
    pairs = list(zip(mats, vecs, strict=True))

    def step(x: np.ndarray) -> np.ndarray:
        for m, v in pairs:
            np.dot(m, v, out=out)
        return out

    return step


def time_variants(
    variants: dict[str, StepFn], xs: np.ndarray, repeats: int, rounds: int
) -> dict[str, np.ndarray]:
    """Returns per-call latencies (s) per variant, interleaved over `rounds` rounds."""
    per_round = repeats // rounds
    samples: dict[str, list[float]] = {name: [] for name in variants}
    names = list(variants)
    clock = time.perf_counter
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for r in range(rounds):
            for name in names[r % len(names) :] + names[: r % len(names)]:
                fn, out = variants[name], samples[name]
                for k in range(min(200, per_round)):  # warm caches for this variant
                    fn(xs[k % len(xs)])
                for k in range(per_round):
                    x = xs[k % len(xs)]
                    t0 = clock()
                    fn(x)
                    out.append(clock() - t0)
    finally:
        if gc_was_enabled:
            gc.enable()
    return {name: np.asarray(v) for name, v in samples.items()}


def bench_size(name: str, args: argparse.Namespace) -> list[tuple[str, str, float, float, float]]:
    """Returns rows (size, variant, median µs, p99 µs, nn.LSTM median / this median)."""
    cfg = ModelConfig.preset(name)
    torch.manual_seed(0)
    model = F2FL(cfg).eval()
    rng = np.random.default_rng(0)
    scaler = ChannelScaler.fit(
        rng.normal(0, 2, (1000, cfg.input_size)), rng.normal(0, 2, (1000, cfg.output_size))
    )
    xs = rng.normal(0, 2, (256, cfg.input_size))
    policy = StepPolicy(model, scaler)
    variants: dict[str, StepFn] = {
        "StepPolicy (ours, numpy)": policy.step,
        "nn.LSTM eager, 1 step + state": make_nn_lstm_step(model, scaler),
        "nn.LSTMCell loop": make_lstm_cell_step(model, scaler),
        "torch addmv (same algorithm)": make_torch_addmv_step(model, scaler),
        "GEMV floor (L np.dot only)": make_gemv_floor(cfg),
    }
    # Same numbers before timing: ours vs nn.LSTM over the 256 inputs from a fresh state.
    ours = np.stack([policy.step(x) for x in xs])
    ref = np.stack([variants["nn.LSTM eager, 1 step + state"](x) for x in xs])
    err = float(np.max(np.abs(ours - ref) / scaler.output_std))
    print(
        f"{name}: StepPolicy vs nn.LSTM over {len(xs)} steps, max |Δ|/σ = {err:.1e}",
        file=sys.stderr,
    )
    samples = time_variants(variants, xs, args.repeats, args.rounds)
    base = float(np.median(samples["nn.LSTM eager, 1 step + state"]))
    return [
        (
            name,
            v,
            float(np.median(s)) * 1e6,
            float(np.percentile(s, 99)) * 1e6,
            base / float(np.median(s)),
        )
        for v, s in samples.items()
    ]


def main(argv: list[str] | None = None) -> None:
    """Runs the benchmark and prints a plain-text table."""
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    print(
        f"F2FL single-step latency, batch 1, threads={args.threads}, {args.repeats} steps per "
        f"variant in {args.rounds} interleaved rounds, gc off while timing"
    )
    print(f"{cpu_name()}, {os.cpu_count()} CPUs; torch {torch.__version__}, numpy {np.__version__}")
    rows = [row for size in args.sizes for row in bench_size(size, args)]
    print(f"{'size':<6} {'variant':<31} {'median µs':>10} {'p99 µs':>10} {'nn.LSTM/this':>13}")
    for size, variant, med, p99, ratio in rows:
        print(f"{size:<6} {variant:<31} {med:>10.1f} {p99:>10.1f} {ratio:>12.2f}x")


if __name__ == "__main__":
    main()
