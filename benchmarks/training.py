"""F2FL training throughput in sequence-steps/s: forward, masked MSE, backward, clip, Adam.

Usage: python benchmarks/training.py [--threads 1] [--sizes quick paper] [--repeats 5]
                                     [--batch quick=32 paper=8] [--steps 1000]

Batches are synthetic but shaped like the real data: B sequences × T steps of 22 scaled inputs
and 42 scaled targets, zero-padded like a VFIL batch (a quarter of the sequences end at 2T/3,
as 0.4 Hz demonstrations do), so the masked loss and padding cost what they cost in training.
One warm-up iteration is dropped; the median of the timed ones is reported, with min and max.
"""

from __future__ import annotations

import argparse
import os
import sys

DEFAULT_BATCH = {"smoke": 32, "quick": 32, "paper": 8}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Returns the command-line options."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1, help="torch/BLAS threads (default 1)")
    p.add_argument("--sizes", nargs="+", default=["quick", "paper"], help="ModelConfig presets")
    p.add_argument("--steps", type=int, default=1000, help="steps per sequence T (default 1000)")
    p.add_argument(
        "--batch",
        nargs="*",
        default=[],
        metavar="SIZE=B",
        help="sequences per batch per size (default quick=32 paper=8)",
    )
    p.add_argument("--repeats", type=int, default=5, help="timed iterations per size")
    args = p.parse_args(argv)
    if args.threads < 1 or args.steps < 3 or args.repeats < 1:
        p.error("need --threads ≥ 1, --steps ≥ 3 and --repeats ≥ 1")
    batch = dict(DEFAULT_BATCH)
    for item in args.batch:
        name, _, value = item.partition("=")
        if not value.isdigit() or int(value) < 1:
            p.error(f"--batch {item!r}: expected SIZE=B with B ≥ 1")
        batch[name] = int(value)
    args.batch = batch
    return args


if __name__ == "__main__":
    # BLAS thread pools read these once, at import: set them before numpy and torch load.
    _threads = str(parse_args().threads)
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[_var] = _threads

import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import torch  # noqa: E402

from vfil.model import F2FL, ModelConfig  # noqa: E402
from vfil.train.sequences import masked_mse  # noqa: E402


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


def synthetic_batch(batch: int, steps: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Returns scaled inputs (B, T, 22), targets (B, T, 42) and a (B, T) mask with padding."""
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(batch, steps, 22, generator=gen)
    y = torch.randn(batch, steps, 42, generator=gen)
    mask = torch.ones(batch, steps)
    short = (2 * steps) // 3
    mask[: batch // 4, short:] = 0.0  # a quarter are 0.4 Hz-like: 2/3 of the length
    x[: batch // 4, short:] = 0.0
    y[: batch // 4, short:] = 0.0
    return x, y, mask


def measure(config: ModelConfig, batch: int, steps: int, repeats: int) -> list[float]:
    """Returns the valid sequence-steps per second of each timed training iteration."""
    torch.manual_seed(0)
    model = F2FL(config).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    x, y, mask = synthetic_batch(batch, steps)
    valid = float(mask.sum())
    rates = []
    for i in range(repeats + 1):
        start = time.perf_counter()
        pred, _ = model(x)
        loss = masked_mse(pred, y, mask)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        elapsed = time.perf_counter() - start
        if i:  # the first iteration warms allocators and kernels up
            rates.append(valid / elapsed)
    return rates


def main(argv: list[str] | None = None) -> int:
    """Prints one line per model size."""
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    print(
        f"F2FL training throughput — torch {torch.__version__}, {args.threads} thread(s), "
        f"{os.cpu_count()} CPUs ({cpu_name()}), python {platform.python_version()}"
    )
    print(f"{'size':<8}{'layers×units':>14}{'batch×T':>12}{'median':>12}{'min':>10}{'max':>10}")
    for name in args.sizes:
        config = ModelConfig.preset(name)
        batch = args.batch.get(name, 8)
        rates = measure(config, batch, args.steps, args.repeats)
        print(
            f"{name:<8}{f'{config.num_layers}×{config.hidden_size}':>14}"
            f"{f'{batch}×{args.steps}':>12}{statistics.median(rates):>12,.0f}"
            f"{min(rates):>10,.0f}{max(rates):>10,.0f}  sequence-steps/s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
