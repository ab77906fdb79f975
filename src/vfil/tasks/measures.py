"""Measures of the wiping task: the success criterion and the achieved wiping frequency/amplitude.

Success (paper, "Setup of the Task"): a trial fails if the eraser loses contact with the board at
any time after the pressing phase. :class:`ContactCriterion` judges that as a person watching
would: the eraser is *off the board* at a sample when its normal force is below a threshold or
its felt is lifted above a distance, and contact is *lost* when it stays off for longer than a
window a person or a camera could see (:func:`contact_kept`). Thresholds and their reasons are in
``docs/task.md``. :func:`wiping_success` is the earlier criterion -- any simulator contact gap
longer than ``debounce_s`` -- kept for comparison and for records without force channels.

Frequency (paper, Figs. "Actual frequencies"): measured from the hand's motion along the wiping axis
during the wiping phase (the caller slices the phase).  Method:

1. remove a least-squares line (offset and linear drift) and smooth with a centred 50 ms moving
   average (``smoothing_s``; symmetric, so it delays nothing and leaves periods unchanged, while it
   divides white sensor noise by about 5 at 500 Hz);
2. detect mean crossings with a Schmitt trigger (hysteresis ``h`` = ``hysteresis`` x the robust
   half peak-to-peak, from the 2nd/98th percentiles), so noise near the mean cannot add strokes;
   each crossing time is the zero crossing, linearly interpolated between samples, that precedes
   the trigger;
3. refine the baseline twice: subtract the raw signal's per-cycle means (between consecutive
   upward crossings), linearly interpolated at the cycle centres, which removes slow non-linear
   drift too and the bias of a line fitted over few cycles, and detect again;
4. frequency = (number of full cycles) / (time spanned), pooling upward and downward crossings
   separately (same-direction crossing intervals are whole periods even for asymmetric strokes, and
   a window that is not an integer number of periods does not bias the count);
5. cross-check with the FFT peak (Hann window, zero padding, parabolic interpolation of the log
   magnitude) and report whether the two agree within 10 %.

On synthetic 20-30 s windows at 500 Hz (0.2-1.4 Hz; noise, drift, triangle strokes, non-integer
numbers of periods) the error is below 0.1 % typically and below 0.7 % in the worst case tried
(0.2 Hz, 4 cycles, slow drift of 40 % of the amplitude).  The stroke amplitude is the median over
cycles of half the peak-to-peak of the detrended, unsmoothed signal (sensor noise adds to it).

Fewer than two full strokes (one full cycle: two crossings of the same direction) gives NaN rather
than an exception, so that evaluation can tabulate trials whose motion stalled; the FFT is only a
cross-check, never a fall-back, because below one cycle a frequency is not meaningful.
"""

from __future__ import annotations

import itertools
import math
import numbers
from dataclasses import dataclass

import numpy as np

__all__ = [
    "DEFAULT_DEBOUNCE_S",
    "MAX_DEBOUNCE_S",
    "ContactCriterion",
    "ContactResult",
    "FrequencyDetail",
    "SuccessResult",
    "contact_kept",
    "stroke_amplitude",
    "wiping_frequency",
    "wiping_frequency_detail",
    "wiping_success",
]

DEFAULT_DEBOUNCE_S = 0.006
"""Contact gaps up to this long (s) are ignored: 3 samples at 500 Hz, simulation contact flicker."""
MAX_DEBOUNCE_S = 0.01
"""Largest allowed debounce (s); longer gaps are always a loss of contact."""
DEFAULT_HYSTERESIS = 0.25
"""Schmitt-trigger half-band as a fraction of the robust half peak-to-peak amplitude."""
DEFAULT_SMOOTHING_S = 0.05
"""Width (s) of the centred moving average applied before crossing detection (noise immunity)."""
FFT_AGREEMENT_TOL = 0.10
"""Relative difference (crossings vs FFT) under which the two frequency estimates agree."""
_STILL_REL = 1e-9
_BASELINE_PASSES = 2


@dataclass(frozen=True, slots=True)
class SuccessResult:
    """Outcome of the wiping success criterion, with the evidence behind it."""

    success: bool
    """True when no contact gap after the press is longer than the debounce."""
    first_loss_time_s: float | None
    """Start time (s, from sample 0 of the array) of the first gap longer than the debounce."""
    longest_gap_s: float
    """Longest contact gap after the press (s), including ignored flickers; 0 when none."""
    contact_fraction: float
    """Fraction of the samples after the press that are in contact, in [0, 1]."""
    n_losses: int
    """Number of gaps longer than the debounce after the press."""


@dataclass(frozen=True, slots=True, eq=False)
class FrequencyDetail:
    """Achieved wiping frequency with its per-cycle evidence (times in s from sample 0)."""

    frequency_hz: float
    """Mean frequency from same-direction mean crossings (Hz); NaN below one full cycle."""
    fft_frequency_hz: float
    """FFT-peak frequency with parabolic refinement (Hz), a cross-check; NaN if unavailable."""
    consistent: bool
    """True when both estimates are finite and agree within ``FFT_AGREEMENT_TOL``."""
    n_cycles: int
    """Full cycles counted: (upward crossings - 1) + (downward crossings - 1), clipped at 0."""
    up_crossings_s: np.ndarray
    """Times of upward mean crossings (s)."""
    down_crossings_s: np.ndarray
    """Times of downward mean crossings (s)."""
    periods_s: np.ndarray
    """Per-cycle periods from consecutive same-direction crossings (s), ordered by end time."""
    period_end_times_s: np.ndarray
    """End time of each entry of ``periods_s`` (s), for plots."""
    amplitude_m: float
    """Median half peak-to-peak amplitude over the cycles between upward crossings (m)."""
    hysteresis_m: float
    """Schmitt-trigger half-band used (m)."""


# --------------------------------------------------------------------------- validation helpers


def _check_rate(sample_rate_hz: object) -> float:
    """Validate a positive finite sample rate (Hz)."""
    if isinstance(sample_rate_hz, bool) or not isinstance(sample_rate_hz, numbers.Real):
        raise TypeError(
            f"sample_rate_hz must be a real number, got {type(sample_rate_hz).__name__}"
        )
    rate = float(sample_rate_hz)
    if not math.isfinite(rate) or rate <= 0.0:
        raise ValueError(f"sample_rate_hz must be positive and finite, got {sample_rate_hz!r}")
    return rate


def _as_contact(contact: object) -> np.ndarray:
    """A 1-D bool contact array; numeric 0/1 arrays are accepted, anything else rejected."""
    arr = np.asarray(contact)
    if arr.ndim != 1:
        raise ValueError(f"contact must be 1-D (n,), got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError("contact is empty")
    if arr.dtype == np.bool_:
        return arr
    if np.issubdtype(arr.dtype, np.number) and np.all((arr == 0) | (arr == 1)):
        return arr.astype(bool)
    raise TypeError(f"contact must be a bool array (or 0/1 numbers), got dtype {arr.dtype}")


def _as_position(position: object) -> np.ndarray:
    """A 1-D finite float64 position array (m)."""
    arr = np.asarray(position, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"position must be 1-D (n,), got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError("position is empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError("position contains NaN or infinite values")
    return arr


# --------------------------------------------------------------------------- success


def _check_press_end(press_end_index: object, n: int) -> int:
    """A valid index of the first judged sample of an n-sample record."""
    if isinstance(press_end_index, bool) or not isinstance(press_end_index, numbers.Integral):
        raise TypeError(f"press_end_index must be an integer, got {type(press_end_index).__name__}")
    start = int(press_end_index)
    if not 0 <= start < n:
        raise ValueError(
            f"press_end_index must be in [0, {n - 1}] (a sample after the press is needed), "
            f"got {start}"
        )
    return start


def _false_runs(flags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start indices and lengths of the runs of False in a bool array."""
    lost = np.concatenate(([0], (~flags).astype(np.int8), [0]))
    edges = np.diff(lost)
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    return starts, ends - starts


def wiping_success(
    contact: np.ndarray,
    sample_rate_hz: float,
    press_end_index: int,
    debounce_s: float = DEFAULT_DEBOUNCE_S,
) -> SuccessResult:
    """Paper's success criterion: no eraser-board contact gap > ``debounce_s`` (s) after the press.

    ``contact[i]`` is True when the eraser touches the board at sample ``i`` (time ``i / rate``);
    samples before ``press_end_index`` are not judged, and a gap straddling it counts from it on.
    A gap still open at the end of the array is judged by its length so far.
    """
    flags = _as_contact(contact)
    rate = _check_rate(sample_rate_hz)
    start = _check_press_end(press_end_index, flags.size)
    if isinstance(debounce_s, bool) or not isinstance(debounce_s, numbers.Real):
        raise TypeError(f"debounce_s must be a real number, got {type(debounce_s).__name__}")
    if not 0.0 <= float(debounce_s) <= MAX_DEBOUNCE_S:
        raise ValueError(f"debounce_s must be in [0, {MAX_DEBOUNCE_S}] s, got {debounce_s!r}")

    judged = flags[start:]
    starts, lengths = _false_runs(judged)
    max_ignored = math.floor(float(debounce_s) * rate + 1e-9)  # longest ignored gap (samples)
    losses = lengths > max_ignored
    n_losses = int(np.count_nonzero(losses))
    first_loss = None
    if n_losses:
        first_loss = (start + int(starts[np.argmax(losses)])) / rate
    return SuccessResult(
        success=n_losses == 0,
        first_loss_time_s=first_loss,
        longest_gap_s=float(lengths.max()) / rate if lengths.size else 0.0,
        contact_fraction=float(np.count_nonzero(judged)) / judged.size,
        n_losses=n_losses,
    )


@dataclass(frozen=True, slots=True)
class ContactCriterion:
    """Loss of contact as a person watching would judge it: the eraser presses on the board with
    less than ``min_normal_force_n`` (N), or its felt is lifted more than ``max_lift_m`` (m) off
    the board, continuously for longer than ``window_s`` (s). The reasons for the three numbers
    are in ``docs/task.md``."""

    min_normal_force_n: float = 0.2
    max_lift_m: float = 0.001
    window_s: float = 0.1

    def __post_init__(self) -> None:
        for name in ("min_normal_force_n", "max_lift_m", "window_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise TypeError(f"ContactCriterion.{name} must be a real number, got {value!r}")
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"ContactCriterion.{name}={value!r}: must be finite and >= 0")

    def off_board(self, normal_force_n: np.ndarray, felt_gap_m: np.ndarray) -> np.ndarray:
        """Per sample: True where the eraser is not pressed on the board (bool array)."""
        force = _as_position(normal_force_n)
        gap = _as_position(felt_gap_m)
        if force.shape != gap.shape:
            raise ValueError(f"normal force {force.shape} and felt gap {gap.shape} differ")
        return (force < self.min_normal_force_n) | (gap > self.max_lift_m)


@dataclass(frozen=True, slots=True)
class ContactResult:
    """Outcome of the contact criterion after the press, with the evidence behind it."""

    kept: bool
    """True when no off-board run after the press lasts longer than the window."""
    first_loss_time_s: float | None
    """Start (s, from sample 0) of the first off-board run longer than the window."""
    longest_off_s: float
    """Longest off-board run after the press (s), including the short ones; 0 when none."""
    off_fraction: float
    """Fraction of the samples after the press that are off the board, in [0, 1]."""
    n_losses: int
    """Number of off-board runs longer than the window after the press."""


def contact_kept(
    off_board: np.ndarray, sample_rate_hz: float, press_end_index: int, window_s: float
) -> ContactResult:
    """Judges the per-sample ``off_board`` flags from ``press_end_index`` on: a loss is a run of
    off-board samples whose duration ``n / sample_rate_hz`` exceeds ``window_s`` (s)."""
    off = _as_contact(off_board)
    rate = _check_rate(sample_rate_hz)
    start = _check_press_end(press_end_index, off.size)
    judged = off[start:]
    starts, lengths = _false_runs(~judged)
    losses = lengths / rate > window_s + 1e-12
    n_losses = int(np.count_nonzero(losses))
    first = (start + int(starts[np.argmax(losses)])) / rate if n_losses else None
    return ContactResult(
        kept=n_losses == 0,
        first_loss_time_s=first,
        longest_off_s=float(lengths.max()) / rate if lengths.size else 0.0,
        off_fraction=float(np.count_nonzero(judged)) / judged.size,
        n_losses=n_losses,
    )


# --------------------------------------------------------------------------- frequency


def _schmitt_crossings(y: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Fractional sample indices of upward/downward zero crossings confirmed by a +-h trigger."""
    n = y.size
    state = np.where(y > h, 1, np.where(y < -h, -1, 0)).astype(np.int8)
    idx = np.flatnonzero(state)
    if idx.size < 2:
        return np.empty(0), np.empty(0)
    s = state[idx]
    change = np.flatnonzero(np.diff(s) != 0) + 1  # positions in idx where the state flips
    trig = idx[change]  # first sample beyond the band in the new state
    up_trig = trig[s[change] == 1]
    down_trig = trig[s[change] == -1]
    ar = np.arange(n)
    last_nonpos = np.maximum.accumulate(np.where(y <= 0.0, ar, -1))
    last_nonneg = np.maximum.accumulate(np.where(y >= 0.0, ar, -1))

    j = last_nonpos[up_trig - 1]
    up = j + (-y[j]) / (y[j + 1] - y[j])
    j = last_nonneg[down_trig - 1]
    down = j + y[j] / (y[j] - y[j + 1])
    return up, down


def _centred_mean(y: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average over ``width`` samples (window shrinks symmetrically at the ends)."""
    half = width // 2
    if half == 0 or y.size < 3:
        return y
    half = min(half, (y.size - 1) // 2)
    c = np.concatenate(([0.0], np.cumsum(y)))
    i = np.arange(y.size)
    r = np.minimum(np.minimum(i, y.size - 1 - i), half)  # symmetric radius, smaller at the ends
    return (c[i + r + 1] - c[i - r]) / (2 * r + 1)


def _robust_half_range(y: np.ndarray) -> float:
    """Half the 2nd-98th percentile range: amplitude scale immune to a few outliers (m)."""
    lo, hi = np.percentile(y, [2.0, 98.0])
    return 0.5 * float(hi - lo)


def _cycle_baseline(x: np.ndarray, crossings: np.ndarray) -> np.ndarray:
    """Baseline from the signal's means over whole cycles (between same-direction crossings).

    One cycle gives a constant; more are interpolated at the cycle centres and extended linearly.
    """
    bounds = np.ceil(crossings).astype(np.int64)
    seg_sums = np.add.reduceat(x, bounds)[:-1]  # sums over [b_i, b_{i+1})
    seg_len = np.diff(bounds)
    means = seg_sums / seg_len
    if means.size == 1:
        return np.full(x.size, means[0])
    centres = 0.5 * (bounds[:-1] + bounds[1:] - 1)
    t = np.arange(x.size, dtype=np.float64)
    baseline = np.interp(t, centres, means)
    # extend linearly (not flat) beyond the outer centres, with the slope of the end pieces
    head, tail = t < centres[0], t > centres[-1]
    slope0 = (means[1] - means[0]) / (centres[1] - centres[0])
    slope1 = (means[-1] - means[-2]) / (centres[-1] - centres[-2])
    baseline[head] = means[0] + slope0 * (t[head] - centres[0])
    baseline[tail] = means[-1] + slope1 * (t[tail] - centres[-1])
    return baseline


def _fft_peak(y: np.ndarray, rate: float) -> float:
    """FFT-peak frequency (Hz), Hann window, zero padding, parabolic log-magnitude refinement."""
    n = y.size
    duration = n / rate
    if n < 8:
        return math.nan
    nfft = 1 << max(math.ceil(math.log2(8 * n)), 10)
    spec = np.abs(np.fft.rfft((y - y.mean()) * np.hanning(n), nfft))
    freqs = np.fft.rfftfreq(nfft, 1.0 / rate)
    # skip drift leakage below one cycle per window
    lo = int(np.searchsorted(freqs, 1.0 / duration))
    if lo >= spec.size - 2:
        return math.nan
    k = lo + int(np.argmax(spec[lo:]))
    if k <= lo or k >= spec.size - 1 or spec[k] <= 0.0:
        return float(freqs[k]) if spec[k] > 0.0 else math.nan
    a, b, c = np.log(spec[k - 1 : k + 2] + 1e-300)
    denom = a - 2.0 * b + c
    delta = 0.5 * (a - c) / denom if denom < 0.0 else 0.0
    return float((k + delta) * rate / nfft)


def _cycles(up: np.ndarray, down: np.ndarray) -> tuple[int, float]:
    """Full cycles and the time they span (samples), pooling both crossing directions."""
    cycles, span = 0, 0.0
    for c in (up, down):
        if c.size >= 2:
            cycles += c.size - 1
            span += float(c[-1] - c[0])
    return cycles, span


def _empty_detail(fft_hz: float, h: float) -> FrequencyDetail:
    """Detail for a signal without one full cycle."""
    empty = np.empty(0)
    empty.setflags(write=False)
    return FrequencyDetail(
        frequency_hz=math.nan,
        fft_frequency_hz=fft_hz,
        consistent=False,
        n_cycles=0,
        up_crossings_s=empty,
        down_crossings_s=empty,
        periods_s=empty,
        period_end_times_s=empty,
        amplitude_m=math.nan,
        hysteresis_m=h,
    )


def wiping_frequency_detail(
    position_along_axis_m: np.ndarray,
    sample_rate_hz: float,
    *,
    hysteresis: float = DEFAULT_HYSTERESIS,
    smoothing_s: float = DEFAULT_SMOOTHING_S,
    min_amplitude_m: float = 0.0,
) -> FrequencyDetail:
    """Achieved wiping frequency (Hz) with per-cycle periods, crossings, amplitude (module doc).

    ``hysteresis`` is the trigger half-band as a fraction of the robust half peak-to-peak; a signal
    whose robust half peak-to-peak is <= ``min_amplitude_m`` (m) counts as not moving (NaN).
    """
    x = _as_position(position_along_axis_m)
    rate = _check_rate(sample_rate_hz)
    if not 0.0 < float(hysteresis) < 1.0:
        raise ValueError(f"hysteresis must be in (0, 1), got {hysteresis!r}")
    if not 0.0 <= float(smoothing_s) <= 1.0:
        raise ValueError(f"smoothing_s must be in [0, 1] s, got {smoothing_s!r}")
    if not float(min_amplitude_m) >= 0.0:
        raise ValueError(f"min_amplitude_m must be >= 0, got {min_amplitude_m!r}")
    n = x.size
    if n < 4:
        return _empty_detail(math.nan, 0.0)

    t = np.arange(n, dtype=np.float64)
    slope, intercept = np.polyfit(t - t.mean(), x, 1)
    y = x - (intercept + slope * (t - t.mean()))
    half_range = _robust_half_range(y)
    still = max(float(min_amplitude_m), _STILL_REL * max(1.0, float(np.max(np.abs(x)))))
    if half_range <= still:  # no motion: only round-off or sub-threshold jitter left
        return _empty_detail(math.nan, 0.0)
    width = max(1, round(float(smoothing_s) * rate))
    ys = _centred_mean(y, width)
    h = float(hysteresis) * _robust_half_range(ys)
    up, down = _schmitt_crossings(ys, h)

    # The line fitted over a window of few cycles is biased by the oscillation itself; replace it
    # by the raw signal's means over whole cycles (twice: the cycle bounds move a little).
    for _ in range(_BASELINE_PASSES):
        bounds = up if up.size >= 2 else down
        if bounds.size < 2:
            break
        y = x - _cycle_baseline(x, bounds)
        ys = _centred_mean(y, width)
        h = float(hysteresis) * _robust_half_range(ys)
        up, down = _schmitt_crossings(ys, h)

    fft_hz = _fft_peak(y, rate)
    cycles, span = _cycles(up, down)
    if cycles == 0 or span <= 0.0:
        return _empty_detail(fft_hz, h)
    freq = cycles * rate / span

    periods, ends = [], []
    for c in (up, down):
        if c.size >= 2:
            periods.append(np.diff(c))
            ends.append(c[1:])
    period_arr = np.concatenate(periods) / rate
    end_arr = np.concatenate(ends) / rate
    order = np.argsort(end_arr, kind="stable")
    period_arr, end_arr = period_arr[order], end_arr[order]

    # cycles between consecutive upward (else downward) crossings, on the unsmoothed signal
    bounds = np.ceil(up if up.size >= 2 else down).astype(np.int64)
    halves = [0.5 * float(np.ptp(y[a:b])) for a, b in itertools.pairwise(bounds)]
    amplitude = float(np.median(halves))

    arrays = [up / rate, down / rate, period_arr, end_arr]
    for arr in arrays:
        arr.setflags(write=False)
    consistent = bool(
        math.isfinite(fft_hz) and abs(freq - fft_hz) <= FFT_AGREEMENT_TOL * max(fft_hz, 1e-300)
    )
    return FrequencyDetail(
        frequency_hz=freq,
        fft_frequency_hz=fft_hz,
        consistent=consistent,
        n_cycles=cycles,
        up_crossings_s=arrays[0],
        down_crossings_s=arrays[1],
        periods_s=arrays[2],
        period_end_times_s=arrays[3],
        amplitude_m=amplitude,
        hysteresis_m=h,
    )


def wiping_frequency(
    position_along_axis_m: np.ndarray,
    sample_rate_hz: float,
    *,
    hysteresis: float = DEFAULT_HYSTERESIS,
    smoothing_s: float = DEFAULT_SMOOTHING_S,
    min_amplitude_m: float = 0.0,
) -> float:
    """Achieved wiping frequency (Hz) from the motion along the wiping axis; NaN below one cycle."""
    return wiping_frequency_detail(
        position_along_axis_m,
        sample_rate_hz,
        hysteresis=hysteresis,
        smoothing_s=smoothing_s,
        min_amplitude_m=min_amplitude_m,
    ).frequency_hz


def stroke_amplitude(
    position_along_axis_m: np.ndarray,
    sample_rate_hz: float,
    *,
    hysteresis: float = DEFAULT_HYSTERESIS,
    smoothing_s: float = DEFAULT_SMOOTHING_S,
) -> float:
    """Stroke amplitude (m): median over full cycles of half peak-to-peak; NaN below one cycle."""
    return wiping_frequency_detail(
        position_along_axis_m, sample_rate_hz, hysteresis=hysteresis, smoothing_s=smoothing_s
    ).amplitude_m
