"""Lateral load transfer ratio LTR, its peak and the first time |LTR| reaches 1 (paper section 5.3).

    LTR = (Fz_left - Fz_right) / (Fz_left + Fz_right),  Fz_left = Fz_LF + Fz_LR, Fz_right = Fz_RF + Fz_RR

from the four tyres' vertical loads (N, corner order LF, LR, RF, RR, last axis). |LTR| = 1 when one
side's wheels carry nothing (lift-off). Records: (*batch, n, 4) sampled every ``dt_s`` from ``t0_s``.
The threshold time is interpolated linearly in |LTR| between the two samples that straddle it (the
first sample if the record starts at or beyond it); NaN marks "never" in arrays.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ehers_common.validation import ParameterError, check_finite, check_positive, check_range
from ehers_metrics.corner_arrays import as_time_chunk, check_corner_array

ROLLOVER_THRESHOLD = 1.0


def load_transfer_ratio(tyre_loads) -> np.ndarray:
    """LTR from tyre loads (..., 4) in N; shape (...)."""
    loads = check_corner_array("tyre_loads", tyre_loads, "N")
    left = loads[..., 0] + loads[..., 1]
    right = loads[..., 2] + loads[..., 3]
    total = left + right
    if np.any(total <= 0):
        raise ParameterError(f"total tyre load = {float(np.min(total))!r} N must be > 0 (the bus is airborne)")
    return (left - right) / total


def _signed_peak(ltr: np.ndarray) -> np.ndarray:
    index = np.argmax(np.abs(ltr), axis=-1)
    return np.take_along_axis(ltr, index[..., None], axis=-1)[..., 0]


def _first_crossing(abs_ltr: np.ndarray, previous_abs: np.ndarray, first_index: int, threshold: float,
                    dt_s: float, t0_s: float) -> np.ndarray:
    """Time |LTR| first reaches ``threshold`` in a chunk (NaN if not), interpolating from the previous sample.

    ``previous_abs`` (...) is |LTR| of the sample before the chunk (NaN at the start of the record);
    ``first_index`` is the record index of the chunk's first sample.
    """
    joined = np.concatenate([previous_abs[..., None], abs_ltr], axis=-1)
    reached = joined[..., 1:] >= threshold
    crossing = np.argmax(reached, axis=-1) + 1  # position in ``joined``
    before = np.take_along_axis(joined, (crossing - 1)[..., None], axis=-1)[..., 0]
    at = np.take_along_axis(joined, crossing[..., None], axis=-1)[..., 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        fraction = np.where(np.isnan(before) | (before >= threshold), 1.0, (threshold - before) / (at - before))
    time = t0_s + dt_s * (first_index + crossing - 2 + fraction)
    return np.where(reached.any(axis=-1), time, np.nan)


@dataclass(frozen=True)
class LoadTransferResult:
    """Signed LTR of largest magnitude and first time |LTR| >= threshold (s, NaN = never); batch_shape arrays."""

    peak_ltr: np.ndarray
    threshold_time_s: np.ndarray
    threshold: float

    def threshold_time_or_none(self) -> float | None:
        """For an unbatched record: the threshold time, or None if |LTR| never reached the threshold."""
        value = float(self.threshold_time_s)
        return None if np.isnan(value) else value


def _check_timing(dt_s: float, t0_s: float, threshold: float) -> tuple[float, float, float]:
    return (check_positive("dt_s", dt_s, unit="s"), check_finite("t0_s", t0_s),
            check_range("threshold", threshold, 0.0, None, low_inclusive=False))


def load_transfer_metrics(tyre_loads, dt_s: float, t0_s: float = 0.0,
                          threshold: float = ROLLOVER_THRESHOLD) -> LoadTransferResult:
    """Peak LTR and threshold time of whole records of tyre loads (*batch, n, 4)."""
    dt_s, t0_s, threshold = _check_timing(dt_s, t0_s, threshold)
    ltr = load_transfer_ratio(tyre_loads)
    if ltr.ndim < 1 or ltr.shape[-1] == 0:
        raise ParameterError(f"tyre_loads shape = {np.shape(tyre_loads)} must be (*batch, n >= 1, 4)")
    start = np.full(ltr.shape[:-1], np.nan)
    return LoadTransferResult(_signed_peak(ltr), _first_crossing(np.abs(ltr), start, 0, threshold, dt_s, t0_s),
                              threshold)


class LoadTransferAccumulator:
    """Streaming LTR metrics: ``update(tyre_loads)`` with (*batch, n, 4) or one step (*batch, 4).

    The work is the compiled :func:`ehers_metrics.score_kernels.load_transfer_update`; :meth:`update_members`
    runs it on a range of members (threads on disjoint ranges, then :meth:`samples_added` once)."""

    def __init__(self, dt_s: float, batch_shape: tuple[int, ...] = (), t0_s: float = 0.0,
                 threshold: float = ROLLOVER_THRESHOLD):
        self.dt_s, self.t0_s, self.threshold = _check_timing(dt_s, t0_s, threshold)
        self.batch_shape = tuple(int(size) for size in batch_shape)
        members = math.prod(self.batch_shape)
        self._peak = np.zeros(members)
        self._time = np.full(members, np.nan)
        self._last_abs = np.full(members, np.nan)
        self.sample_count = 0

    def update(self, tyre_loads) -> None:
        loads = as_time_chunk("tyre_loads", tyre_loads, self.batch_shape)
        members, n = self._peak.shape[0], loads.shape[-2]
        if n == 0:
            return
        self.update_members(np.ascontiguousarray(loads.reshape(members, n, 4)), n, 0, members)
        self.samples_added(n)

    def update_members(self, tyre_loads: np.ndarray, n: int, lo: int, hi: int) -> None:
        """:meth:`update`'s work for members lo .. hi - 1, without the GIL: tyre loads (members, >= n, 4) N (the
        first n steps are the chunk; members flattened from batch_shape); then :meth:`samples_added`. Refuses
        (ParameterError, load_transfer_ratio's) a load that is not finite or a total load <= 0, before any change."""
        from ehers_metrics import score_kernels  # numba: loaded with the first update, not on import

        code = score_kernels.load_transfer_update(lo, hi, tyre_loads, n, self.sample_count, self.threshold,
                                                  self.dt_s, self.t0_s, self._peak, self._time, self._last_abs)
        if code != score_kernels.OK:
            load_transfer_ratio(tyre_loads[lo:hi, :n])
            raise RuntimeError(f"load_transfer_update refused members {lo}..{hi - 1} (code {code}) but the checks pass")

    def samples_added(self, n: int) -> None:
        """Bookkeeping once every member took a chunk of ``n`` steps (:meth:`update_members`)."""
        self.sample_count += n

    def result(self) -> LoadTransferResult:
        if self.sample_count == 0:
            raise ParameterError("no samples: the LTR metrics need at least one step of tyre loads")
        return LoadTransferResult(self._peak.reshape(self.batch_shape).copy(),
                                  self._time.reshape(self.batch_shape).copy(), self.threshold)
