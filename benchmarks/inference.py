"""Single-step F2FL latency: StepPolicy (full, prepared) vs nn.LSTM one step vs LSTMCell loop.

Usage: python benchmarks/inference.py [--threads 1] [--repeats 2000] [--sizes paper quick]
                                      [--flush-mb 0] [--ensemble 3]

Every variant runs batch 1, one step per call, with state carried, on the same random weights
and inputs, interleaved in rounds so that machine noise hits them alike. StepPolicy's time
includes scaling raw input, the finite checks and unscaling the output; the torch baselines
time only the network (plus tensor wrapping). StepPolicy rows:
  full step       step() with no prepare() before it: all of a step's work;
  prepared step   step() alone, timed after an untimed prepare(): the latency from input to
                  output when the runtime prepares between steps;
  prepare()       prepare() alone, timed after an untimed step(): the work moved off the path;
  step+prepare    step(x, prepare_next=True): the total work per step when preparing;
  ensemble of K   EnsemblePolicy of K members (other random weights), full and prepared step:
                  what `vfil ensemble` and `vfil reproduce --ensemble` cost per model step.
Reference rows: "GEMV floor" is the bare matrix–vector products (np.dot, float32, StepPolicy's
layout), which at batch 1 bound any implementation: all L fused [W_ih | b | W_hh] products for
a full step, the L W_ih ones alone for a prepared step. With --flush-mb N, N MiB are written
between the untimed setup and each timed call, evicting the weights from L1/L2 as the rest of a
control period would (the cost of the flush itself is not timed).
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
    p.add_argument(
        "--flush-mb", type=int, default=0, help="MiB written before each timed call (default 0)"
    )
    p.add_argument(
        "--ensemble", type=int, default=3, help="members of the ensemble rows (default 3; 0: none)"
    )
    args = p.parse_args(argv)
    if args.ensemble < 0:
        p.error("need --ensemble ≥ 0")
    if args.threads < 1 or args.repeats < args.rounds or args.rounds < 1 or args.flush_mb < 0:
        p.error("need --threads ≥ 1, --rounds ≥ 1, --repeats ≥ --rounds and --flush-mb ≥ 0")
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
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from vfil.model import F2FL, ChannelScaler, ModelConfig, StepPolicy  # noqa: E402
from vfil.model.ensemble import EnsemblePolicy  # noqa: E402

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


def make_gemv_floor(config: ModelConfig, fused: bool) -> StepFn:
    """Returns a step doing only the L GEMVs, v @ M with M (inputs, 4H) float32 in one block.

    fused: [x | 1 | h] @ [W_ih; b; W_hh]^T per layer (a full step's products); otherwise
    [x | 1] @ [W_ih; r]^T (a prepared step's: the input half, the recurrent half as one row).
    """
    hid = config.hidden_size
    widths = [
        (config.input_size if k == 0 else hid) + 1 + (hid if fused else 0)
        for k in range(config.num_layers)
    ]
    rng = np.random.default_rng(0)
    block = rng.standard_normal(4 * hid * sum(widths)).astype(np.float32)
    mats, start = [], 0
    for w in widths:
        mats.append(block[start : start + 4 * hid * w].reshape(w, 4 * hid))
        start += 4 * hid * w
    vecs = [rng.standard_normal(w).astype(np.float32) for w in widths]
    out = np.empty(4 * hid, dtype=np.float32)
    pairs = list(zip(mats, vecs, strict=True))

    def step(x: np.ndarray) -> np.ndarray:
        for m, v in pairs:
            np.dot(v, m, out=out)
        return out

    return step


@dataclass(frozen=True)
class Variant:
    """One timed call `fn(x)`, after an untimed `setup(x)` (when given) before each call."""

    fn: Callable[[np.ndarray], object]
    setup: Callable[[np.ndarray], object] | None = None


def make_flush(mebibytes: int) -> Callable[[], None]:
    """Returns a function that writes `mebibytes` MiB (evicting caches), or does nothing."""
    if mebibytes == 0:
        return lambda: None
    junk = np.zeros(mebibytes * 2**20 // 8)

    def flush() -> None:
        np.add(junk, 1.0, out=junk)

    return flush


def time_variants(
    variants: dict[str, Variant], xs: np.ndarray, args: argparse.Namespace
) -> dict[str, np.ndarray]:
    """Returns per-call latencies (s) per variant, interleaved over `args.rounds` rounds."""
    per_round = args.repeats // args.rounds
    samples: dict[str, list[float]] = {name: [] for name in variants}
    names = list(variants)
    clock = time.perf_counter
    flush = make_flush(args.flush_mb)
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for r in range(args.rounds):
            for name in names[r % len(names) :] + names[: r % len(names)]:
                fn, setup, out = variants[name].fn, variants[name].setup, samples[name]
                for k in range(min(200, per_round)):  # warm caches for this variant
                    if setup is not None:
                        setup(xs[k % len(xs)])
                    fn(xs[k % len(xs)])
                for k in range(per_round):
                    x = xs[k % len(xs)]
                    if setup is not None:
                        setup(x)
                    flush()
                    t0 = clock()
                    fn(x)
                    out.append(clock() - t0)
    finally:
        if gc_was_enabled:
            gc.enable()
    return {name: np.asarray(v) for name, v in samples.items()}


NN_LSTM = "nn.LSTM eager, 1 step + state"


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
    full, prepared, prep_only, chained = (StepPolicy(model, scaler) for _ in range(4))

    def step_then_discard(x: np.ndarray) -> None:
        prep_only.step(x)

    def step_and_prepare(x: np.ndarray) -> np.ndarray:
        return chained.step(x, prepare_next=True)

    def prepare(_: np.ndarray) -> None:
        prepared.prepare()

    def prepare_only(_: np.ndarray) -> None:
        prep_only.prepare()

    nn_lstm = make_nn_lstm_step(model, scaler)

    def make_ensemble() -> EnsemblePolicy:
        members = []
        for k in range(args.ensemble):
            torch.manual_seed(1 + k)
            members.append(StepPolicy(F2FL(cfg).eval(), scaler))
        return EnsemblePolicy(members)

    variants = {
        "ours: full step (no prepare)": Variant(full.step),
        "ours: prepared step (latency)": Variant(prepared.step, setup=prepare),
        "ours: prepare() alone": Variant(prepare_only, setup=step_then_discard),
        "ours: step + prepare (work)": Variant(step_and_prepare),
        NN_LSTM: Variant(nn_lstm),
        "nn.LSTMCell loop": Variant(make_lstm_cell_step(model, scaler)),
        "GEMV floor, full (L fused)": Variant(make_gemv_floor(cfg, fused=True)),
        "GEMV floor, prepared (L W_ih)": Variant(make_gemv_floor(cfg, fused=False)),
    }
    if args.ensemble:  # one stepped in full, one prepared between its steps
        whole, ready = make_ensemble(), make_ensemble()
        variants[f"ensemble of {args.ensemble}: full step"] = Variant(whole.step)
        variants[f"ensemble of {args.ensemble}: prepared"] = Variant(
            ready.step, setup=lambda _: ready.prepare()
        )
    # Same numbers before timing, over the 256 inputs from a fresh state: ours unprepared and
    # prepared (must agree bit for bit) vs nn.LSTM.
    ours = np.stack([full.step(x) for x in xs])
    ours_prepared = np.stack([chained.step(x, prepare_next=True) for x in xs])
    ref = np.stack([nn_lstm(x) for x in xs])
    err = float(np.max(np.abs(ours - ref) / scaler.output_std))
    same = "bit-identical" if np.array_equal(ours, ours_prepared) else "DIFFERENT"
    print(
        f"{name}: StepPolicy vs nn.LSTM over {len(xs)} steps, max |Δ|/σ = {err:.1e}; "
        f"prepared vs unprepared: {same}",
        file=sys.stderr,
    )
    samples = time_variants(variants, xs, args)
    base = float(np.median(samples[NN_LSTM]))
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
        f"variant in {args.rounds} interleaved rounds, gc off while timing, "
        f"{args.flush_mb} MiB flushed before each timed call"
    )
    print(f"{cpu_name()}, {os.cpu_count()} CPUs; torch {torch.__version__}, numpy {np.__version__}")
    rows = [row for size in args.sizes for row in bench_size(size, args)]
    print(f"{'size':<6} {'variant':<31} {'median µs':>10} {'p99 µs':>10} {'nn.LSTM/this':>13}")
    for size, variant, med, p99, ratio in rows:
        print(f"{size:<6} {variant:<31} {med:>10.1f} {p99:>10.1f} {ratio:>12.2f}x")


if __name__ == "__main__":
    main()
