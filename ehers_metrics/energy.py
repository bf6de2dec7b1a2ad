"""The paper's regenerated-power metric ENG, the mean power and the harvested energy (docs/model.md section 3).

    P_eng(t) = R (I_LF^2 + I_LR^2 + I_RF^2 + I_RR^2)          W, four units, load resistance R
    ENG      = sqrt( (1/T) integral (P_eng(t) / 4)^2 dt )     W, r.m.s. of the mean power per unit
    mean power = (1/T) integral P_eng dt,  energy = integral P_eng dt  (J)

Currents: shape (*batch, n, 4), time then corner (LF, LR, RF, RR), sampled every ``dt_s``.
Load resistance: broadcast against one step's currents (*batch, 4): a scalar, (4,) per unit,
(*batch, 1) per batch member, or (*batch, 4) per member and unit. (With a different R per unit, P_eng is
the sum of R_i I_i^2.) Integrals use the rectangle rule: sample k stands for [t_k, t_k + dt).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ehers_common.validation import ParameterError, check_positive
from ehers_metrics.corner_arrays import CORNERS, as_time_chunk, check_corner_array

UNITS = CORNERS


def _check_resistance(load_resistance_ohm, step_shape: tuple[int, ...]) -> np.ndarray:
    resistance = np.asarray(load_resistance_ohm, dtype=float)
    bad = ~(np.isfinite(resistance) & (resistance > 0))
    if np.any(bad):
        raise ParameterError(f"load_resistance_ohm = {float(resistance[bad].flat[0])!r} ohm is outside the "
                             "allowed range > 0 (finite)")
    try:
        np.broadcast_shapes(resistance.shape, step_shape)
    except ValueError:
        raise ParameterError(
            f"load_resistance_ohm shape = {resistance.shape} does not broadcast against one step's currents "
            f"{step_shape} (use a scalar, (4,), (*batch, 1) or (*batch, 4))"
        ) from None
    return resistance


def regenerated_power(currents, load_resistance_ohm) -> np.ndarray:
    """P_eng = sum over the four units of R I^2 (W), shape (*batch, n) (docs/model.md section 3)."""
    values = check_corner_array("currents", currents, "A", min_ndim=2)
    resistance = _check_resistance(load_resistance_ohm, values.shape[:-2] + (UNITS,))
    per_step = np.expand_dims(np.atleast_1d(resistance), -2)  # (..., 1, 4 or 1): same R at every step
    return np.sum(per_step * values**2, axis=-1)


@dataclass(frozen=True)
class EnergyResult:
    """ENG (W), mean total power (W), harvested energy (J), duration (s); arrays of shape batch_shape."""

    eng_w: np.ndarray
    mean_power_w: np.ndarray
    energy_j: np.ndarray
    duration_s: float


def _result(sum_power, sum_quarter_power_squared, sample_count: int, dt_s: float) -> EnergyResult:
    if sample_count == 0:
        raise ParameterError("no samples: ENG needs at least one step of currents")
    return EnergyResult(
        eng_w=np.sqrt(sum_quarter_power_squared / sample_count),
        mean_power_w=sum_power / sample_count,
        energy_j=sum_power * dt_s,
        duration_s=sample_count * dt_s,
    )


def energy_metrics(currents, load_resistance_ohm, dt_s: float) -> EnergyResult:
    """ENG, mean power and energy of whole records of currents (*batch, n, 4)."""
    check_positive("dt_s", dt_s, unit="s")
    power = regenerated_power(currents, load_resistance_ohm)
    return _result(power.sum(axis=-1), ((power / UNITS) ** 2).sum(axis=-1), power.shape[-1], dt_s)


class EnergyAccumulator:
    """Streaming ENG: ``update(currents, load_resistance_ohm)`` with (*batch, n, 4) or one step (*batch, 4).

    The work is the compiled :func:`ehers_metrics.score_kernels.energy_update`; :meth:`update_members` runs
    it on a range of members (threads on disjoint ranges, then :meth:`samples_added` once)."""

    def __init__(self, dt_s: float, batch_shape: tuple[int, ...] = ()):
        self.dt_s = check_positive("dt_s", dt_s, unit="s")
        self.batch_shape = tuple(int(size) for size in batch_shape)
        members = math.prod(self.batch_shape)
        self._sum_power = np.zeros(members)
        self._sum_quarter_power_squared = np.zeros(members)
        self.sample_count = 0

    def update(self, currents, load_resistance_ohm) -> None:
        values = as_time_chunk("currents", currents, self.batch_shape)
        step_shape = self.batch_shape + (UNITS,)
        resistance = _check_resistance(load_resistance_ohm, step_shape)
        if np.broadcast_shapes(resistance.shape, step_shape) != step_shape:
            raise ParameterError(f"load_resistance_ohm shape = {resistance.shape} does not broadcast against one "
                                 f"step's currents {step_shape} (use a scalar, (4,), (*batch, 1) or (*batch, 4))")
        members, n = self._sum_power.shape[0], values.shape[-2]
        per_member = np.ascontiguousarray(np.broadcast_to(resistance, step_shape).reshape(members, 1, UNITS))
        self.update_members(np.ascontiguousarray(values.reshape(members, n, UNITS)), per_member, n, 0, members)
        self.samples_added(n)

    def update_members(self, currents: np.ndarray, load_resistance_ohm: np.ndarray, n: int, lo: int,
                       hi: int) -> None:
        """:meth:`update`'s work for members lo .. hi - 1, without the GIL: currents (members, >= n, 4) A (the
        first n steps are the chunk; members flattened from batch_shape), load resistances (members, 1, 4)
        ohm, or (members, >= n, 4) per step; then :meth:`samples_added`. Refuses (ParameterError) a current
        that is not finite or a resistance not finite and > 0, before any change."""
        from ehers_metrics import score_kernels  # numba: loaded with the first update, not on import

        code = score_kernels.energy_update(lo, hi, currents, load_resistance_ohm, n, self._sum_power,
                                           self._sum_quarter_power_squared)
        if code != score_kernels.OK:
            check_corner_array("currents", currents[lo:hi, :n], "A", min_ndim=2)
            per_step = load_resistance_ohm[lo:hi, :n]
            _check_resistance(per_step, per_step.shape)
            raise RuntimeError(f"energy_update refused members {lo}..{hi - 1} (code {code}) but the checks pass")

    def samples_added(self, n: int) -> None:
        """Bookkeeping once every member took a chunk of ``n`` steps (:meth:`update_members`)."""
        self.sample_count += n

    def result(self) -> EnergyResult:
        return _result(self._sum_power.reshape(self.batch_shape),
                       self._sum_quarter_power_squared.reshape(self.batch_shape), self.sample_count, self.dt_s)
