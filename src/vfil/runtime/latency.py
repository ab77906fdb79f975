"""The follower's tracking lag behind its reference: the estimator and its cache.

The lead of :mod:`vfil.runtime.interpolation` compensates the follower's own lag behind the
command it is given — 4-channel control is a servo with finite bandwidth, and at a faster label
the same lag in s is a larger phase of the motion, which VFIL's time normalization does not
remove. The lag is *measured*, never tuned on closed-loop success: a known leader is replayed on
the trial's rig (:mod:`vfil.eval.latency`) and the delay of the follower's measured angles behind
the commanded ones is the shift that best aligns them (least squares) on the joints that carry
the motion.

:func:`tracking_lag_s` is the estimator (pure; tested on synthetic known delays);
:class:`LagCache` keeps measured lags in a small JSON file keyed by a hash of what was measured
(rig configuration, label, replayed leader), written atomically.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vfil.atomic import write_json_atomically

CACHE_VERSION = 1


def motion_joints(reference: np.ndarray, fraction: float = 0.25) -> tuple[int, ...]:
    """Joints whose reference angle spread (std, rad) is at least ``fraction`` of the largest."""
    spread = np.asarray(reference, dtype=float).std(axis=0)
    if not np.isfinite(spread).all() or spread.max() <= 0:
        raise ValueError("reference does not move: no joint to measure a lag on")
    return tuple(int(j) for j in np.flatnonzero(spread >= fraction * spread.max()))


def tracking_lag_s(
    reference: np.ndarray,
    response: np.ndarray,
    sample_period_s: float,
    max_lag_s: float = 0.1,
) -> float:
    """Delay (s) of ``response`` behind ``reference`` (both (n,) or (n, joints), same clock).

    The lag d minimizes Σ_joints min_a Σ_{t∈W} (y(t) − a·r(t − d))², each signal's mean over
    the window removed (a steady offset such as a sag under pressing, or a gain, is not a
    delay), over |d| ≤ ``max_lag_s``; W is the samples at least ``max_lag_s`` from either
    end, so every candidate compares the same response samples against the reference shifted
    within the record. The integer minimum is refined below one sample by a parabola through
    it and its neighbours. (A plain cross-correlation peak is biased here: for lags far below
    the period its peak is flatter than the edge effects of a finite window.) A response ahead
    of its reference gives d < 0.
    """
    r = np.asarray(reference, dtype=float)
    y = np.asarray(response, dtype=float)
    if r.ndim == 1:
        r, y = r[:, None], y[:, None]
    if r.shape != y.shape or r.ndim != 2:
        raise ValueError(f"reference {r.shape} and response {y.shape} must have the same shape")
    n = len(r)
    m = round(max_lag_s / sample_period_s)
    if m < 1 or n < 4 * m + 3:
        raise ValueError(f"{n} samples are too few for lags up to {max_lag_s} s")
    w = n - 2 * m
    yw = y[m : m + w]
    yw = yw - yw.mean(axis=0)
    lags = np.arange(-m, m + 1)
    # Windows of r shifted by d: r[m - d : m - d + w] for every d, as one strided view.
    shifted = np.lib.stride_tricks.sliding_window_view(r, w, axis=0)[m - lags]  # (L, J, w)
    shifted = shifted - shifted.mean(axis=2, keepdims=True)
    # With the best gain a per joint (y ≈ a·r(t − d)): residual = |y|² − (y·r_d)² / |r_d|².
    dot = np.einsum("ljw,wj->lj", shifted, yw)
    energy = np.einsum("ljw,ljw->lj", shifted, shifted)
    cost = (np.square(yw).sum(axis=0)[None] - dot**2 / np.maximum(energy, 1e-300)).sum(axis=1)
    i = int(np.argmin(cost))
    offset = 0.0
    if 0 < i < len(cost) - 1:
        a, b, c = cost[i - 1], cost[i], cost[i + 1]
        curvature = a - 2 * b + c
        if curvature > 0:
            offset = 0.5 * (a - c) / curvature
    return float((lags[i] + offset) * sample_period_s)


def lag_key(what: dict[str, object]) -> str:
    """A stable hash of what a lag was measured on (JSON-able: rig config, label, leader)."""
    text = json.dumps(what, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:24]


@dataclass
class LagCache:
    """Measured tracking lags in one JSON file: ``{"version", "entries": {key: record}}``."""

    path: Path

    def _read(self) -> dict[str, dict[str, object]]:
        try:
            payload = json.loads(Path(self.path).read_text())
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as exc:
            raise ValueError(f"{self.path}: unreadable tracking-lag cache ({exc})") from exc
        if not isinstance(payload, dict) or payload.get("version") != CACHE_VERSION:
            return {}  # another version's cache: measure again, overwrite on the next put
        entries = payload.get("entries", {})
        return entries if isinstance(entries, dict) else {}

    def get(self, key: str) -> dict[str, object] | None:
        """The record stored under ``key``, or None."""
        record = self._read().get(key)
        if record is None:
            return None
        lag = record.get("lag_s")
        if not isinstance(lag, (int, float)) or not math.isfinite(lag):
            return None
        return record

    def put(self, key: str, record: dict[str, object]) -> None:
        """Stores ``record`` under ``key`` (read, merge, write atomically)."""
        entries = self._read()
        entries[key] = record
        write_json_atomically(
            Path(self.path), {"version": CACHE_VERSION, "entries": dict(sorted(entries.items()))}
        )
