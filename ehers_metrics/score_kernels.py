"""The streaming accumulators' compiled updates over a range of batch members (numba, nogil).

ComfortAccumulator, EnergyAccumulator and LoadTransferAccumulator update through these kernels, and so does
EpisodeScorer's hand-over of a chunk: one copy of the streaming logic, run by the graph's metrics node and by
the in-process engine (whose two threads each update their own members, ``ehers_cosim.engine``). A kernel
touches only members lo .. hi - 1 of the arrays it is given, so threads on disjoint ranges need no lock.

Each kernel does numpy's operations in numpy's order, so the numbers are those of the accumulators' former
numpy code bit for bit: the weighting is scipy.signal.sosfilt's direct form II transposed (ISO 2631-1 weightings
as second-order sections, ehers_metrics.weighting_digital), a sum over time is numpy's pairwise summation
(:func:`pairwise_sum`), a running sum numpy's cumsum (sequential), a sum over the four corners sequential.
Inputs are checked before any state changes: a kernel returns :data:`OK` or the code of the first bad input
(the callers raise the ParameterError naming it).
"""
from __future__ import annotations

import numpy as np
from numba import njit

OK = 0
#: a current (or a load resistance) is NaN or inf, or a load resistance is <= 0
BAD_CURRENTS = 1
BAD_RESISTANCE = 2
#: a tyre load is NaN or inf / the total tyre load of a step is <= 0 (airborne)
BAD_TYRE_LOADS = 3
AIRBORNE = 4

#: numpy's pairwise summation: blocks of at most this many terms are summed with 8 accumulators
_PAIRWISE_BLOCK = 128


@njit(cache=True, nogil=True, error_model="numpy")
def _block_sum(values, start, count):
    """numpy's pairwise summation of at most _PAIRWISE_BLOCK terms: 8 accumulators, then the rest."""
    if count < 8:
        total = 0.0
        for i in range(count):
            total += values[start + i]
        return total
    r0, r1, r2, r3 = values[start], values[start + 1], values[start + 2], values[start + 3]
    r4, r5, r6, r7 = values[start + 4], values[start + 5], values[start + 6], values[start + 7]
    i = 8
    end = count - count % 8
    while i < end:
        j = start + i
        r0 += values[j]
        r1 += values[j + 1]
        r2 += values[j + 2]
        r3 += values[j + 3]
        r4 += values[j + 4]
        r5 += values[j + 5]
        r6 += values[j + 6]
        r7 += values[j + 7]
        i += 8
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < count:
        total += values[start + i]
        i += 1
    return total


@njit(cache=True, nogil=True, error_model="numpy")
def pairwise_sum(values, start, count):
    """Sum of values[start:start + count] in numpy's order (``np.add.reduce`` of a contiguous axis: the
    pairwise summation of numpy's umath loops: a range of more than 128 terms is split at half its length,
    less that modulo 8, and the halves' sums added; a block of <= 128 by :func:`_block_sum`), so the same
    bits. The recursion runs on an explicit stack (numba's cache does not hold recursive functions)."""
    if count <= _PAIRWISE_BLOCK:
        return _block_sum(values, start, count)
    starts = np.empty(64, dtype=np.int64)
    counts = np.empty(64, dtype=np.int64)
    left_sums = np.empty(64)
    right_pending = np.zeros(64, dtype=np.bool_)  # the left half's sum is in left_sums: the right half runs
    starts[0], counts[0], depth = start, count, 0
    while True:
        if counts[depth] > _PAIRWISE_BLOCK:  # split: descend into the left half
            half = counts[depth] // 2
            half -= half % 8
            starts[depth + 1], counts[depth + 1] = starts[depth], half
            right_pending[depth] = False
            depth += 1
            continue
        value = _block_sum(values, starts[depth], counts[depth])
        while True:  # hand the value up: a left half starts its right sibling, a right half closes its parent
            if depth == 0:
                return value
            depth -= 1
            if not right_pending[depth]:
                half = counts[depth] // 2
                half -= half % 8
                left_sums[depth] = value
                right_pending[depth] = True
                starts[depth + 1], counts[depth + 1] = starts[depth] + half, counts[depth] - half
                depth += 1
                break
            value = left_sums[depth] + value


@njit(cache=True, nogil=True, inline="always")
def _maximum(a, b):
    """np.maximum(a, b): a NaN wins."""
    return a if (a >= b or a != a) else b


@njit(cache=True, nogil=True, error_model="numpy")
def comfort_update(lo, hi, signal, n, sos, section_count, unit_state, state, initialise, sum_squares,
                   sum_fourth, peak, max_window_sum, window_squares):
    """ComfortAccumulator.update's work for members lo .. hi - 1: ``signal`` (3, members, >= n), the chunk's
    accelerations (first n columns), m/s^2 without gravity.

    Per axis c: the weighting's sections ``sos[c, :section_count[c]]`` ([b0 b1 b2 1 a1 a2], direct form II
    transposed as scipy.signal.sosfilt) with the state ``state[c, s, member]`` (2 values), first set to
    ``unit_state[c, s]`` x the first sample when ``initialise`` (a constant signal before the start); then
    the sums of a_w^2 and a_w^4 (ISO 2631-1 eqs. 1, 5), the peak |a_w| and the running 1 s sums of a_w^2
    (eq. 2, linear integration) over ``window_squares[member, c]`` (the last N squares) and their maximum
    (the MTVV, eq. 3). Arrays (members, 3) / (members, 3, N), updated in place."""
    window = window_squares.shape[2]
    weighted = np.empty(n)
    squares = np.empty(n)
    cumulative = np.empty(window + n)
    for m in range(lo, hi):
        for c in range(3):
            if n == 0:
                continue
            sections = section_count[c]
            if initialise:
                first = signal[c, m, 0]
                for s in range(sections):
                    state[c, s, m, 0] = unit_state[c, s, 0] * first
                    state[c, s, m, 1] = unit_state[c, s, 1] * first
            for i in range(n):
                value = signal[c, m, i]
                for s in range(sections):
                    x_n = value
                    value = sos[c, s, 0] * x_n + state[c, s, m, 0]
                    state[c, s, m, 0] = sos[c, s, 1] * x_n - sos[c, s, 4] * value + state[c, s, m, 1]
                    state[c, s, m, 1] = sos[c, s, 2] * x_n - sos[c, s, 5] * value
                weighted[i] = value
            chunk_peak = abs(weighted[0])
            for i in range(n):
                squares[i] = weighted[i] * weighted[i]
                chunk_peak = _maximum(chunk_peak, abs(weighted[i]))
            sum_squares[m, c] += pairwise_sum(squares, 0, n)
            for i in range(n):
                weighted[i] = squares[i] * squares[i]  # (weighted reused for the fourth powers)
            sum_fourth[m, c] += pairwise_sum(weighted, 0, n)
            peak[m, c] = _maximum(peak[m, c], chunk_peak)
            # running sums: cumsum of [window, squares], sum i = cumulative[N + i] - cumulative[i]
            total = 0.0
            for j in range(window):
                total += window_squares[m, c, j]
                cumulative[j] = total
            for i in range(n):
                total += squares[i]
                cumulative[window + i] = total
            chunk_max = _maximum(cumulative[window] - cumulative[0], 0.0)
            for i in range(n):
                chunk_max = _maximum(chunk_max, _maximum(cumulative[window + i] - cumulative[i], 0.0))
            max_window_sum[m, c] = _maximum(max_window_sum[m, c], chunk_max)
            if n >= window:
                for j in range(window):
                    window_squares[m, c, j] = squares[n - window + j]
            else:
                for j in range(window - n):
                    window_squares[m, c, j] = window_squares[m, c, j + n]
                for j in range(n):
                    window_squares[m, c, window - n + j] = squares[j]
    return OK


@njit(cache=True, nogil=True, error_model="numpy")
def energy_update(lo, hi, currents, resistance, n, sum_power, sum_quarter_power_squared):
    """EnergyAccumulator.update's work for members lo .. hi - 1 (docs/model.md section 3): currents
    (members, >= n, 4) A; load resistance (members, 1 or >= n, 4) ohm, per step when it has the steps;
    P_eng = sum over the units of R I^2, then the sums of P_eng and of (P_eng / 4)^2 over the chunk.
    Returns BAD_CURRENTS / BAD_RESISTANCE (nothing updated) for a non-finite current or a resistance not
    finite and > 0 in the range."""
    per_step = resistance.shape[1] > 1
    for m in range(lo, hi):
        for k in range(n):
            kr = k if per_step else 0
            for j in range(4):
                if not np.isfinite(currents[m, k, j]):
                    return BAD_CURRENTS
                r = resistance[m, kr, j]
                if not (np.isfinite(r) and r > 0.0):
                    return BAD_RESISTANCE
    power = np.empty(n)
    quarter_squared = np.empty(n)
    for m in range(lo, hi):
        for k in range(n):
            kr = k if per_step else 0
            total = 0.0
            for j in range(4):
                current = currents[m, k, j]
                total += resistance[m, kr, j] * (current * current)
            power[k] = total
            quarter = total / 4.0
            quarter_squared[k] = quarter * quarter
        sum_power[m] += pairwise_sum(power, 0, n)
        sum_quarter_power_squared[m] += pairwise_sum(quarter_squared, 0, n)
    return OK


@njit(cache=True, nogil=True, error_model="numpy")
def load_transfer_update(lo, hi, tyre_loads, n, first_index, threshold, dt_s, t0_s, peak, threshold_time_s,
                         last_abs):
    """LoadTransferAccumulator.update's work for members lo .. hi - 1 (paper section 5.3): tyre loads
    (members, >= n, 4) N; LTR = (left - right) / (left + right) per step, the signed LTR of largest
    magnitude (the first of equals), the first time |LTR| >= threshold, interpolated linearly from the
    sample before (``last_abs``, NaN at the record's start; ``first_index`` the chunk's first sample).
    Returns BAD_TYRE_LOADS / AIRBORNE (nothing updated) for a non-finite load or a total load <= 0."""
    for m in range(lo, hi):
        for k in range(n):
            for j in range(4):
                if not np.isfinite(tyre_loads[m, k, j]):
                    return BAD_TYRE_LOADS
    for m in range(lo, hi):
        for k in range(n):
            left = tyre_loads[m, k, 0] + tyre_loads[m, k, 1]
            right = tyre_loads[m, k, 2] + tyre_loads[m, k, 3]
            if not left + right > 0.0:
                return AIRBORNE
    for m in range(lo, hi):
        if n == 0:
            continue
        best, best_abs = 0.0, -1.0
        crossing = -1
        before = last_abs[m]
        for k in range(n):
            left = tyre_loads[m, k, 0] + tyre_loads[m, k, 1]
            right = tyre_loads[m, k, 2] + tyre_loads[m, k, 3]
            ltr = (left - right) / (left + right)
            magnitude = abs(ltr)
            if magnitude > best_abs:  # np.argmax: the first of equal magnitudes
                best, best_abs = ltr, magnitude
            if crossing < 0 and magnitude >= threshold:
                crossing = k
                at = magnitude
            if crossing < 0:
                before = magnitude
            if k == n - 1:
                last_abs[m] = magnitude
        if best_abs > abs(peak[m]):
            peak[m] = best
        if crossing >= 0 and threshold_time_s[m] != threshold_time_s[m]:
            if before != before or before >= threshold:
                fraction = 1.0
            else:
                fraction = (threshold - before) / (at - before)
            threshold_time_s[m] = t0_s + dt_s * ((first_index + crossing - 1) + fraction)
    return OK
