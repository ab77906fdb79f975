"""Average the weights of a training run's last snapshots into one checkpoint (RUN/averaged).

usage: python scripts/average_snapshots.py RUN [--last 5] [--out NAME]

Weight averaging over the end of a run's cosine schedule (Izmailov et al. 2018, "Averaging
Weights Leads to Wider Optima"): the mean of the ``--last`` snapshots' tensors (every
``snapshot_every`` epochs), with the scaler, method and normalization of the run (identical in
every snapshot: checked). A recipe experiment, chosen on probes disjoint from the evaluation's
(scripts/average_probe.sh); nothing in the library depends on it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from vfil.model import load_checkpoint, save_checkpoint
from vfil.train.run_dir import snapshot_dirs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a training run directory")
    parser.add_argument("--last", type=int, default=5, help="snapshots to average (default 5)")
    parser.add_argument("--out", default="averaged", help="checkpoint name under RUN")
    args = parser.parse_args()
    snapshots = snapshot_dirs(args.run)[-args.last :]
    if len(snapshots) < 2:
        raise SystemExit(f"{args.run}: fewer than 2 snapshots to average")
    loaded = [load_checkpoint(path) for path in snapshots]
    first = loaded[0]
    for other in loaded[1:]:
        same = (other.config, other.method, other.normalization) == (
            first.config,
            first.method,
            first.normalization,
        )
        scaler_same = all(
            torch.equal(a, b)
            for a, b in zip(
                first.scaler.to_tensors().values(), other.scaler.to_tensors().values(), strict=True
            )
        )
        if not (same and scaler_same):
            raise SystemExit(f"{other.path}: not the same model, method or scaler as {first.path}")
    states = [c.model.state_dict() for c in loaded]
    mean = {k: torch.stack([s[k].double() for s in states]).mean(0).float() for k in states[0]}
    model = first.model
    model.load_state_dict(mean)
    last = loaded[-1]
    extra = dict(last.extra)
    extra.update(
        kind="averaged",
        averaged_epochs=[int(c.extra.get("epoch", -1)) for c in loaded],
        averaged_from=[str(p) for p in snapshots],
    )
    manifest = save_checkpoint(
        args.run / args.out,
        model,
        first.scaler,
        extra,
        method=first.method,
        normalization=first.normalization,
    )
    print(f"{manifest.parent}: mean of epochs {extra['averaged_epochs']}")


if __name__ == "__main__":
    main()
