"""Compiled kernel of the EHERS unit's step: the ONLY implementation of the unit's physics
(:mod:`ehers_suspension.unit` documents the model and calls :func:`unit_step`; docs/model.md section 1).

numba ``@njit(cache=True)``: one call advances every unit of a batch over all its substeps, looping over
units and substeps in compiled code, so the per-step cost is one Python call instead of ~60 numpy calls. The
substep is branch-free (the freewheel and stick cases both computed, the right values selected) and the loop
over the units innermost (:func:`_unit_lanes`), so LLVM vectorises it (4 units per AVX2 vector).
Each expression keeps the operand order of the numpy formulation it replaced, so the results are the
same IEEE operations (bitwise equal, no fastmath). ``error_model="numpy"``: a division by zero gives
inf/nan as numpy does instead of raising.

The two pressure-drop laws are plain functions usable on numpy arrays (``compressibility`` and the tests
call them through :func:`ehers_suspension.unit.valve_pressure_drop`) and compiled into the kernel: one
definition for both.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ehers_common.noalias import NoAliasCompiler

#: Rows of the coefficient table (n_coefficients, n_units) that :func:`unit_step` reads, in this order
#: (short names of ``unit.broadcast_coefficients``).
COEFFICIENT_NAMES: tuple[str, ...] = (
    "A", "D", "J", "Ke", "Kt", "Ri", "L", "p_crack", "r_v", "k_v", "R_l", "k_l", "C_l", "B", "T_c", "F_seal", "p_L",
)
#: Rows of the output table (n_outputs, n_units) that :func:`unit_step` writes: ``unit.UnitOutputs``' fields.
OUTPUT_NAMES: tuple[str, ...] = (
    "damper_force", "current", "voltage", "shaft_speed", "pressure_high", "pressure_low", "motor_pressure_drop",
    "motor_flow", "freewheel_fraction", "power_mechanical_input", "power_load", "power_generator_resistance",
    "power_generator_core", "power_friction", "power_seal", "power_valves", "power_lines", "power_leakage",
    "power_numerical", "stored_energy",
)
_VOLTAGE, _STORED = 2, 19  # not averaged over the substeps: R * mean current, end-of-step energy

#: ``unit_step``'s return value when every input is valid; otherwise 1, 2, 3 = stroke, stroke_rate,
#: load resistance has a bad element (nothing was computed, the outputs are untouched).
INPUTS_OK = 0


def valve_drop(p_crack, r_v, k_v, flow):
    """Check-valve drop G(q) = p_crack + r_v q + k_v q^2 at flow q >= 0 (docs/model.md section 1; Hopsan)."""
    return p_crack + flow * (r_v + k_v * flow)


def line_drop(R_l, k_l, flow):
    """Line drop R_l q + k_l q |q| (laminar Hagen-Poiseuille + minor losses)."""
    return flow * (R_l + k_l * np.abs(flow))


_valve_drop = njit(cache=True, inline="always")(valve_drop)
_line_drop = njit(cache=True, inline="always")(line_drop)


@njit(cache=True, error_model="numpy", inline="always")
def _substep(A, D, J, Ke, Kt, Ri, L, p_crack, r_v, k_v, R_l, k_l, C_l, B, T_c, F_seal, p_L,
             Q, direction, rate, speed_old, current_old, resistance, dt):
    """One backward-Euler substep of one unit, closed form (unit module docstring).

    Returns (speed, current, damper_force, shaft_speed, pressure_high, pressure_low, motor_drop, motor_flow,
    freewheel, then the powers in OUTPUT_NAMES order)."""
    # Generator, backward Euler: I1 = (L/dt I0 + Ke w1) / (L/dt + Ri + R): affine in w1.
    inductive = L / dt
    electric = inductive + Ri + resistance
    generator_damping = Kt * Ke / electric  # N m s/rad
    torque_offset = T_c + Kt * inductive * current_old / electric  # N m (Coulomb while sliding + L term)
    # Shaft, backward Euler: J (w1 - w0)/dt = D dp_m - (B + c_g) w1 - torque_offset  ->  w1 = alpha + beta dp_m
    inertial = J / dt
    shaft = inertial + B + generator_damping
    alpha = (inertial * speed_old - torque_offset) / shaft
    beta = D / shaft
    gamma = D * beta + C_l  # motor flow q_m = D alpha + gamma dp_m
    # Bypass flow b >= 0 (freewheel): q_m = Q + b with dp_m = -(c0 + c1 b + c2 b^2), i.e.
    # gamma c2 b^2 + (1 + gamma c1) b + (Q - D alpha + gamma c0) = 0; open iff the constant term < 0.
    c0 = 2.0 * p_crack + Q * (r_v + R_l + (k_v + k_l) * Q)
    c1 = r_v + R_l + (k_v + 2.0 * k_l) * Q
    c2 = 0.5 * k_v + k_l
    quad_a = gamma * c2
    quad_b = 1.0 + gamma * c1
    quad_c = Q - D * alpha + gamma * c0
    # (branch-free: both cases computed, the right one selected, so the loop over the units vectorises; a case
    # not taken may divide by zero, harmlessly: error_model="numpy")
    freewheel = quad_c < 0.0
    discriminant = quad_b * quad_b - 4.0 * quad_a * quad_c
    root = -2.0 * quad_c / (quad_b + np.sqrt(discriminant if discriminant > 0.0 else 0.0))
    bypass = root if freewheel else 0.0
    motor_drop = (Q + bypass - D * alpha) / gamma
    speed = alpha + beta * motor_drop
    # Coulomb stick: no positive sliding solution -> shaft at rest, the piston flow leaks through the motor.
    stick = speed < 0.0
    leak_drop = Q / C_l
    leak_drop = leak_drop if C_l > 0.0 else 0.0
    speed = 0.0 if stick else speed
    bypass = 0.0 if stick else bypass
    motor_drop = leak_drop if stick else motor_drop
    freewheel = freewheel and not stick
    current = (inductive * current_old + Ke * speed) / electric

    motor_flow = Q + bypass
    line = _line_drop(R_l, k_l, motor_flow)
    high_node = p_L + motor_drop + line
    half_bypass = 0.5 * bypass
    delivery_drop = _valve_drop(p_crack, r_v, k_v, Q + half_bypass)
    pressure_high = high_node + delivery_drop
    pressure_low = p_L - delivery_drop
    force = direction * (A * (pressure_high - pressure_low) + F_seal)
    return (
        speed, current, force, pressure_high, pressure_low, motor_drop, motor_flow, 1.0 if freewheel else 0.0,
        force * rate,  # power_mechanical_input
        resistance * current**2,  # power_load
        Ri * current**2,  # power_generator_resistance
        (Kt - Ke) * current * speed,  # power_generator_core
        (B * speed + T_c) * speed,  # power_friction
        F_seal * np.abs(rate),  # power_seal
        2.0 * (Q + half_bypass) * delivery_drop + bypass * _valve_drop(p_crack, r_v, k_v, half_bypass),  # valves
        motor_flow * line,  # power_lines
        C_l * motor_drop**2,  # power_leakage
        (0.5 * J * (speed - speed_old) ** 2 + 0.5 * L * (current - current_old) ** 2) / dt,  # power_numerical
    )


@njit(cache=True)
def _first_bad(values, low):
    """Index of the first element that is not finite (or not > low when low is finite), else -1."""
    for i in range(values.shape[0]):
        value = values[i]
        if not np.isfinite(value) or value <= low:
            return i
    return -1


@njit(cache=True, error_model="numpy", inline="always")
def _unit_terms(coefficients, i, rate, resistance, speed, current, dt):
    """One substep of unit i (:func:`_substep` on its coefficients, stroke rate, load resistance and state)."""
    c = coefficients
    v = rate[i]
    A = c[0, i]
    return _substep(A, c[1, i], c[2, i], c[3, i], c[4, i], c[5, i], c[6, i], c[7, i], c[8, i], c[9, i], c[10, i],
                    c[11, i], c[12, i], c[13, i], c[14, i], c[15, i], c[16, i], A * np.abs(v), np.sign(v), v,
                    speed[i], current[i], resistance[i], dt)


@njit(cache=True, error_model="numpy", pipeline_class=NoAliasCompiler)
def _unit_lanes(coefficients, rate, resistance, speed, current, substeps, sub_dt, new_speed, new_current, out):
    """:func:`unit_step`'s substeps: the state at t into ``new_speed``, ``new_current``, then substep by
    substep a loop over the units (straight-line code: it vectorises, 4 units per vector; every lane rounds
    as the scalar code), the outputs summed into the rows ``out`` (a tuple of 1-D arrays: no overlap)."""
    n = rate.shape[0]
    for i in range(n):  # the state through the substeps lives in new_speed, new_current
        new_speed[i] = speed[i]
        new_current[i] = current[i]
    # substep by substep, each a loop over the units (straight-line code: it vectorises, 4 units per vector)
    for i in range(np.uint64(0), np.uint64(n)):
        terms = _unit_terms(coefficients, i, rate, resistance, new_speed, new_current, sub_dt)
        new_speed[i], new_current[i] = terms[0], terms[1]
        # rows: damper_force, current, (voltage), shaft_speed, then terms[3:] in order
        out[0][i], out[1][i], out[3][i] = terms[2], terms[1], terms[0]
        out[4][i], out[5][i], out[6][i], out[7][i], out[8][i] = terms[3], terms[4], terms[5], terms[6], terms[7]
        out[9][i], out[10][i], out[11][i], out[12][i], out[13][i] = terms[8], terms[9], terms[10], terms[11], terms[12]
        out[14][i], out[15][i], out[16][i], out[17][i], out[18][i] = (terms[13], terms[14], terms[15], terms[16],
                                                                      terms[17])
    for substep in range(1, substeps):
        for i in range(np.uint64(0), np.uint64(n)):
            terms = _unit_terms(coefficients, i, rate, resistance, new_speed, new_current, sub_dt)
            new_speed[i], new_current[i] = terms[0], terms[1]
            out[0][i] += terms[2]
            out[1][i] += terms[1]
            out[3][i] += terms[0]
            out[4][i] += terms[3]
            out[5][i] += terms[4]
            out[6][i] += terms[5]
            out[7][i] += terms[6]
            out[8][i] += terms[7]
            out[9][i] += terms[8]
            out[10][i] += terms[9]
            out[11][i] += terms[10]
            out[12][i] += terms[11]
            out[13][i] += terms[12]
            out[14][i] += terms[13]
            out[15][i] += terms[14]
            out[16][i] += terms[15]
            out[17][i] += terms[16]
            out[18][i] += terms[17]


@njit(cache=True, error_model="numpy")
def unit_step(coefficients, stroke, rate, resistance, speed, current, dt, substeps,
              new_speed, new_current, out):
    """Advance every unit by ``dt`` in ``substeps`` backward-Euler substeps, inputs held (unit.EhersUnits.step).

    1-D arrays over the units: ``stroke``, ``rate`` (stroke rate, m/s), ``resistance`` (ohm), ``speed``,
    ``current`` (state at t); ``coefficients`` (len(COEFFICIENT_NAMES), n). Writes ``new_speed``,
    ``new_current`` and ``out`` (len(OUTPUT_NAMES), n): substep means, R * mean current, stored energy at
    the end. Returns INPUTS_OK, or which input has a non-finite (or, for R, non-positive) element.
    """
    if _first_bad(stroke, -np.inf) >= 0:
        return 1
    if _first_bad(rate, -np.inf) >= 0:
        return 2
    if _first_bad(resistance, 0.0) >= 0:
        return 3
    sub_dt = dt / substeps
    n = rate.shape[0]
    rows = (out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7], out[8], out[9], out[10], out[11], out[12],
            out[13], out[14], out[15], out[16], out[17], out[18], out[19])
    _unit_lanes(coefficients, rate, resistance, speed, current, substeps, sub_dt, new_speed, new_current, rows)
    for i in range(n):
        if substeps > 1:
            for row in range(_STORED):
                if row != _VOLTAGE:
                    out[row, i] = out[row, i] / substeps
        out[_VOLTAGE, i] = out[1, i] * resistance[i]
        w, I = new_speed[i], new_current[i]  # noqa: E741
        out[_STORED, i] = 0.5 * coefficients[2, i] * w**2 + 0.5 * coefficients[6, i] * I**2
    return INPUTS_OK
