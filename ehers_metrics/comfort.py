"""ISO 2631-1:1997 ride-comfort values: weighted r.m.s., a_v, running r.m.s./MTVV, VDV, crest factor.

Input: the acceleration the passenger feels, m/s^2, per axis (REP-103: x forward, y left, z up), already
free of gravity. An IMU reports specific force with +g on z (REP-145): subtract g from z first. (A g left
in changes nothing as long as z starts at its steady level, since the 0.4 Hz high-pass removes a constant
and the filter starts in the steady state of the first sample; but a record whose first samples are off
that level would turn the 9.81 m/s^2 offset into a large weighted step.)

Batch functions take weighted signals with time on the last axis; :func:`comfort_metrics` weights and
evaluates three axes at once; :class:`ComfortAccumulator` gives the same numbers from chunks without
storing the history (running sums, the sosfilt states and the 1 s window of squared samples).

Integration is the rectangle rule on the samples: (1/T) integral a^2 dt = mean(a^2), integral a^4 dt =
sum(a^4) / fs. The running r.m.s. uses linear integration (ISO 2631-1 eq. 2, not the exponential form of
its note) over tau = 1 s = round(tau fs) samples, with the signal taken as zero before it starts.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ehers_common.validation import ParameterError, check_non_negative, check_positive
from ehers_interfaces.conditions import PAPER_K  # the paper's multiplying factors kx, ky, kz (the episode's default)
from ehers_metrics.weighting_analog import check_weighting_name
from ehers_metrics.weighting_digital import (
    DEFAULT_DESIGN,
    WeightingFilter,
    apply_weighting,
    check_sampling_rate,
    check_settled_length,
    settling_time_s,
)

#: ISO 2631-1 clause 7.2.3: the comfort factors for a seated person, seat surface.
COMFORT_K = (1.0, 1.0, 1.0)
#: ISO 2631-1 Table 1: Wd on x and y, Wk on z (seated, seat surface).
SEAT_WEIGHTINGS = ("Wd", "Wd", "Wk")
#: ISO 2631-1 clause 6.3.1: integration time of the running r.m.s. for the MTVV.
MTVV_INTEGRATION_TIME_S = 1.0

#: ISO 2631-1 Annex C.2.3: likely reactions (label, lower m/s^2 inclusive, upper m/s^2 exclusive); they overlap.
COMFORT_REACTIONS: tuple[tuple[str, float, float], ...] = (
    ("not uncomfortable", 0.0, 0.315),
    ("a little uncomfortable", 0.315, 0.63),
    ("fairly uncomfortable", 0.5, 1.0),
    ("uncomfortable", 0.8, 1.6),
    ("very uncomfortable", 1.25, 2.5),
    ("extremely uncomfortable", 2.0, math.inf),
)


def check_k_factors(k) -> tuple[float, float, float]:
    """Three finite multiplying factors kx, ky, kz >= 0."""
    values = tuple(k)
    if len(values) != 3:
        raise ParameterError(f"k = {k!r} must be three factors kx, ky, kz (each >= 0)")
    return tuple(check_non_negative(f"k{axis}", value) for axis, value in zip("xyz", values))


def _rms_from_sum(sum_of_squares, sample_count: int):
    return np.sqrt(sum_of_squares / sample_count)


def _vdv_from_sum(sum_of_fourth_powers, fs_hz: float):
    return (sum_of_fourth_powers / fs_hz) ** 0.25


def _crest_from(peak, rms) -> np.ndarray:
    peak, rms = np.asarray(peak, dtype=float), np.asarray(rms, dtype=float)
    return np.where(rms > 0, peak / np.where(rms > 0, rms, 1.0), np.nan)


def _window_length(fs_hz: float, integration_time_s: float) -> int:
    check_positive("integration_time_s", integration_time_s, unit="s")
    return max(1, int(round(integration_time_s * fs_hz)))


def _window_sums(previous_squares: np.ndarray, new_squares: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sums of the last N squares ending at each new sample, and the last N squares to carry on.

    ``previous_squares`` (..., N) is the window before the chunk (zeros before the signal starts).
    """
    window = previous_squares.shape[-1]
    joined = np.concatenate([previous_squares, new_squares], axis=-1)
    cumulative = np.cumsum(joined, axis=-1)
    cumulative = np.concatenate([np.zeros(joined.shape[:-1] + (1,)), cumulative], axis=-1)
    sums = cumulative[..., window + 1:] - cumulative[..., 1:-window]
    return np.maximum(sums, 0.0), joined[..., -window:]


def _check_weightings(weightings) -> tuple[str, str, str]:
    names = tuple(weightings)
    if len(names) != 3:
        raise ParameterError(f"weightings = {weightings!r} must name three weightings (x, y, z)")
    return tuple(check_weighting_name(name) for name in names)


def _check_settled(sample_count: int, weightings, fs_hz: float) -> None:
    """Refuse a record shorter than the slowest of ``weightings`` needs to settle."""
    check_settled_length(sample_count, max(set(weightings), key=settling_time_s), fs_hz)


def weighted_rms(weighted) -> np.ndarray:
    """a_w = sqrt((1/T) integral a_w^2 dt) over the last axis (ISO 2631-1 clause 6.1, eq. 1)."""
    values = np.asarray(weighted, dtype=float)
    return _rms_from_sum(np.sum(values**2, axis=-1), values.shape[-1])


def vibration_total_value(a_xw, a_yw, a_zw, k=PAPER_K) -> np.ndarray:
    """a_v = sqrt((kx a_xw)^2 + (ky a_yw)^2 + (kz a_zw)^2) (ISO 2631-1 clause 6.5, eq. 9; docs/model.md section 3)."""
    kx, ky, kz = check_k_factors(k)
    return np.sqrt((kx * np.asarray(a_xw)) ** 2 + (ky * np.asarray(a_yw)) ** 2 + (kz * np.asarray(a_zw)) ** 2)


def vibration_dose_value(weighted, fs_hz: float) -> np.ndarray:
    """VDV = (integral a_w^4 dt)^(1/4), m/s^1.75, over the last axis (ISO 2631-1 clause 6.3.2, eq. 5)."""
    values = np.asarray(weighted, dtype=float)
    return _vdv_from_sum(np.sum(values**4, axis=-1), check_positive("fs_hz", fs_hz, unit="Hz"))


def running_rms(weighted, fs_hz: float, integration_time_s: float = MTVV_INTEGRATION_TIME_S) -> np.ndarray:
    """Linear running r.m.s. a_w(t0) = sqrt((1/tau) integral_{t0-tau}^{t0} a_w^2 dt) at every sample
    (ISO 2631-1 clause 6.3.1, eq. 2); the signal is zero before it starts."""
    values = np.asarray(weighted, dtype=float)
    window = _window_length(check_positive("fs_hz", fs_hz, unit="Hz"), integration_time_s)
    sums, _ = _window_sums(np.zeros(values.shape[:-1] + (window,)), values**2)
    return np.sqrt(sums / window)


def maximum_transient_vibration_value(weighted, fs_hz: float,
                                      integration_time_s: float = MTVV_INTEGRATION_TIME_S) -> np.ndarray:
    """MTVV = max over t0 of the running r.m.s. (ISO 2631-1 clause 6.3.1, eq. 3), last axis."""
    return np.max(running_rms(weighted, fs_hz, integration_time_s), axis=-1)


def crest_factor(weighted) -> np.ndarray:
    """Peak |a_w| / r.m.s. of the weighted signal (ISO 2631-1 clause 6.2.1); NaN for a zero signal."""
    values = np.asarray(weighted, dtype=float)
    return _crest_from(np.max(np.abs(values), axis=-1), weighted_rms(values))


def comfort_reactions(a_v: float) -> list[str]:
    """The ISO 2631-1 Annex C.2.3 reactions whose (overlapping) ranges contain ``a_v`` (m/s^2)."""
    value = check_non_negative("a_v", a_v, unit="m/s^2")
    return [label for label, low, high in COMFORT_REACTIONS if low <= value < high]


@dataclass(frozen=True)
class ComfortResult:
    """ISO 2631-1 values of one run (arrays of shape batch_shape, per-axis ones with a last axis x, y, z)."""

    fs_hz: float
    sample_count: int
    k: tuple[float, float, float]
    weightings: tuple[str, str, str]
    weighted_rms: np.ndarray  # (*batch, 3) m/s^2
    vdv: np.ndarray  # (*batch, 3) m/s^1.75
    peak: np.ndarray  # (*batch, 3) m/s^2, max |a_w|
    mtvv: np.ndarray  # (*batch, 3) m/s^2

    @property
    def duration_s(self) -> float:
        return self.sample_count / self.fs_hz

    @property
    def a_xw(self) -> np.ndarray:
        return self.weighted_rms[..., 0]

    @property
    def a_yw(self) -> np.ndarray:
        return self.weighted_rms[..., 1]

    @property
    def a_zw(self) -> np.ndarray:
        return self.weighted_rms[..., 2]

    @property
    def a_v(self) -> np.ndarray:
        return vibration_total_value(self.a_xw, self.a_yw, self.a_zw, self.k)

    @property
    def crest_factor(self) -> np.ndarray:
        return _crest_from(self.peak, self.weighted_rms)


class ComfortAccumulator:
    """Streaming ISO 2631-1 values: ``update(ax, ay, az)`` with chunks (*batch_shape, n), then ``result()``.

    Keeps per axis the weighting filter state, the sums of a_w^2 and a_w^4, the running peak, the last
    1 s of a_w^2 (for the running r.m.s.) and its running maximum; no history is stored.
    Equal to :func:`comfort_metrics` on the concatenated chunks. The work is the compiled
    :func:`ehers_metrics.score_kernels.comfort_update`; :meth:`update_members` runs it on a range of members
    (threads on disjoint ranges, then :meth:`samples_added` once).
    """

    def __init__(self, fs_hz: float, k=PAPER_K, batch_shape: tuple[int, ...] = (),
                 weightings: tuple[str, str, str] = SEAT_WEIGHTINGS, design: str = DEFAULT_DESIGN):
        self.fs_hz = check_sampling_rate(fs_hz)
        self.k = check_k_factors(k)
        self.batch_shape = tuple(int(size) for size in batch_shape)
        self.weightings = _check_weightings(weightings)
        filters = [WeightingFilter(name, fs_hz, self.batch_shape, design) for name in self.weightings]
        members = math.prod(self.batch_shape)
        sections = max(filt.sos.shape[0] for filt in filters)
        #: per axis: the sections [b0 b1 b2 1 a1 a2] (unused rows zero), their count, the steady state of a unit
        #: input, and the filter state of every member (axis, section, member, 2)
        self._sos = np.zeros((3, sections, 6))
        self._unit_state = np.zeros((3, sections, 2))
        self._section_count = np.array([filt.sos.shape[0] for filt in filters], dtype=np.int64)
        for axis, filt in enumerate(filters):
            self._sos[axis, :filt.sos.shape[0]] = filt.sos
            self._unit_state[axis, :filt.sos.shape[0]] = filt.unit_state
        self._filter_state = np.zeros((3, sections, members, 2))
        self._started = False  # the filter state is set from the first sample of the first non-empty chunk
        window = _window_length(self.fs_hz, MTVV_INTEGRATION_TIME_S)
        self._sum_squares = np.zeros((members, 3))
        self._sum_fourth = np.zeros((members, 3))
        self._peak = np.zeros((members, 3))
        self._max_window_sum = np.zeros((members, 3))
        self._window_squares = np.zeros((members, 3, window))
        self.sample_count = 0
        self.settled_sample_count = 0  # samples filtered before the last restart_statistics()

    def update(self, ax, ay, az) -> None:
        """Add one chunk per axis, each of shape (*batch_shape, n), m/s^2 without gravity."""
        chunks = [np.asarray(values, dtype=float) for values in (ax, ay, az)]
        if any(chunk.shape != chunks[0].shape for chunk in chunks):
            raise ParameterError(f"ax, ay, az shapes {[chunk.shape for chunk in chunks]} must be equal")
        shape = chunks[0].shape
        if shape[:-1] != self.batch_shape or len(shape) != len(self.batch_shape) + 1:
            raise ParameterError(f"chunk shape = {shape} does not fit batch_shape {self.batch_shape} + (n,)")
        n = shape[-1]
        members = self._sum_squares.shape[0]
        signal = np.stack([chunk.reshape(members, n) for chunk in chunks])
        self.update_members(signal, n, 0, signal.shape[1])
        self.samples_added(n)

    def update_members(self, signal: np.ndarray, n: int, lo: int, hi: int) -> None:
        """:meth:`update`'s work for members lo .. hi - 1 of ``signal`` (3, members, >= n: the first n columns
        are the chunk; members flattened from batch_shape), without the GIL; then :meth:`samples_added`."""
        from ehers_metrics import score_kernels  # numba: loaded with the first update, not on import

        score_kernels.comfort_update(lo, hi, signal, n, self._sos, self._section_count, self._unit_state,
                                     self._filter_state, not self._started, self._sum_squares, self._sum_fourth,
                                     self._peak, self._max_window_sum, self._window_squares)

    def samples_added(self, n: int) -> None:
        """Bookkeeping once every member took a chunk of ``n`` samples (:meth:`update_members`)."""
        self.sample_count += n
        self._started = self._started or n > 0

    def restart_statistics(self) -> None:
        """Forget the sums, peaks and running window but keep the filters' state.

        For a scored window after a warm-up: the weighting filters have then settled on the signal's own
        start-up, and the statistics cover only what comes next. ``result()`` then needs no settling
        check (the filters have run for :attr:`settled_sample_count` samples already).
        """
        self.settled_sample_count += self.sample_count
        self._sum_squares[...] = 0.0
        self._sum_fourth[...] = 0.0
        self._peak[...] = 0.0
        self._max_window_sum[...] = 0.0
        self._window_squares[...] = 0.0
        self.sample_count = 0

    def result(self) -> ComfortResult:
        """The values so far; refuses a signal too short for the weightings to settle."""
        _check_settled(self.sample_count + self.settled_sample_count, self.weightings, self.fs_hz)
        shape = self.batch_shape + (3,)
        return ComfortResult(
            fs_hz=self.fs_hz,
            sample_count=self.sample_count,
            k=self.k,
            weightings=self.weightings,
            weighted_rms=_rms_from_sum(self._sum_squares, self.sample_count).reshape(shape),
            vdv=_vdv_from_sum(self._sum_fourth, self.fs_hz).reshape(shape),
            peak=self._peak.reshape(shape).copy(),
            mtvv=np.sqrt(self._max_window_sum / self._window_squares.shape[-1]).reshape(shape),
        )


def comfort_over_window(ax, ay, az, fs_hz: float, start: int, end: int, k=PAPER_K,
                        weightings: tuple[str, str, str] = SEAT_WEIGHTINGS, design: str = DEFAULT_DESIGN) -> ComfortResult:
    """ISO 2631-1 values of samples [start, end) of whole signals, the weighting filters running from sample 0
    (as the bench scores an episode after its warm-up: ComfortAccumulator.restart_statistics)."""
    accumulator = ComfortAccumulator(fs_hz, k, weightings=weightings, design=design)
    signals = [np.asarray(values, dtype=float) for values in (ax, ay, az)]
    if start > 0:
        accumulator.update(*(values[:start] for values in signals))
        accumulator.restart_statistics()
    accumulator.update(*(values[start:end] for values in signals))
    return accumulator.result()


def comfort_band(a_xw: float, a_yw: float, a_zw: float) -> dict:
    """ISO 2631-1 Annex C.2.3 comfort band: a_v with the comfort factors k = 1, 1, 1 (clause 8; docs/model.md section 3.8) and the
    reactions whose ranges contain it."""
    a_v = float(vibration_total_value(a_xw, a_yw, a_zw, COMFORT_K))
    return {"a_v": a_v, "k": list(COMFORT_K), "reactions": comfort_reactions(a_v),
            "bands": [{"label": label, "low_mps2": low, "high_mps2": None if math.isinf(high) else high}
                      for label, low, high in COMFORT_REACTIONS if low <= a_v < high]}


def comfort_metrics(ax, ay, az, fs_hz: float, k=PAPER_K, weightings: tuple[str, str, str] = SEAT_WEIGHTINGS,
                    design: str = DEFAULT_DESIGN) -> ComfortResult:
    """ISO 2631-1 values of whole signals ax, ay, az (*batch, n), m/s^2 without gravity, from the batch functions."""
    signals = [np.asarray(values, dtype=float) for values in (ax, ay, az)]
    if any(values.shape != signals[0].shape for values in signals) or signals[0].ndim < 1:
        raise ParameterError(f"ax, ay, az shapes {[values.shape for values in signals]} must be equal, time last")
    fs_hz = check_sampling_rate(fs_hz)
    weightings = _check_weightings(weightings)
    _check_settled(signals[0].shape[-1], weightings, fs_hz)
    weighted = np.stack([apply_weighting(values, fs_hz, name, design=design)
                         for values, name in zip(signals, weightings)], axis=-2)
    return ComfortResult(
        fs_hz=fs_hz,
        sample_count=signals[0].shape[-1],
        k=check_k_factors(k),
        weightings=weightings,
        weighted_rms=weighted_rms(weighted),
        vdv=vibration_dose_value(weighted, fs_hz),
        peak=np.max(np.abs(weighted), axis=-1),
        mtvv=maximum_transient_vibration_value(weighted, fs_hz),
    )
