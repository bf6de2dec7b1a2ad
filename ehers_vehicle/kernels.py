"""Compiled kernels of the bus: the ONLY implementation of its equations of motion (docs/model.md section 6),
tyre forces and RK4 step (:mod:`ehers_vehicle.bus` documents the model and calls these; :mod:`ehers_vehicle.tyre`
wraps the tyre laws for numpy callers; the engine's and the manoeuvre runner's compiled loops call
:func:`advance` as ``BusModel.advance`` does, so the graph's bus node, the Python loop and the compiled loops
run the same code).

Vectorised over the batch (issue 11). :func:`derivative_of` is one member's derivative as straight-line
scalar code: tuples instead of arrays (corners unrolled, the 10 x 10 mass matrix and its Cholesky solve
generated as scalars, :mod:`ehers_vehicle.mass_solve`), selects instead of branches, and the
transcendentals of :mod:`ehers_vehicle.elementary` (branch-free polynomials, no libm calls) where the old
kernel called libm's atan, sin, cos and exp (~230 calls per member-step). :func:`advance` lays the batch
out as a structure of arrays (one 1-D row per state, batch innermost) and :func:`_derivative_lanes` runs one
RK4 stage of every member in one loop over the members, which LLVM vectorises (AVX2 here: 4 members per ymm
register; :class:`NoAliasCompiler` tells it the rows do not overlap; unsigned indices spare each lane numba's
negative-index wraparound, so rows load as whole vectors). That loop body is latency-bound (llvm-mca, Zen 3:
~5,200 cycles per 4 members at IPC 1.3 against ~2,000 for its instructions alone), so :func:`derivative_of`
runs the four corners side by side: each corner's contact and load, then the slip-angle atans and exps of
all four and the sixteen Magic Formula curves with their sines and cosines in one interleaved stream
(``atan4``, ``exp4``, ``atan16``, ``sincos16`` of :mod:`ehers_vehicle.elementary`), whose chains the
processor overlaps (the same operations per value: the same numbers). A stage in which no member has a
longitudinal force on a front corner (the constant-speed ride: rear-axle drive, no service brake) runs the
rolling-front variant (:func:`_front_rolls`, :func:`_tyre_forces_rolling_front`): the front corners' Fx = 0
and G_yk = 1 are exact there, so their longitudinal curves are skipped (10 curves instead of 16). No fastmath and no contraction: the
vector lanes and the scalar remainder iterations round alike, so a member's numbers do not depend on the
batch size or its place in it (tests/test_vehicle_kernels_simd.py). Against the libm kernel the scores
differ by < 1e-10 relative (the functions are within 1-2 ulp of libm's; same test file). The small
helpers are ``forceinline`` (inlined by LLVM, not numba's IR inliner, which needed gigabytes for this
much code). ``error_model="numpy"``: division by zero gives inf/nan as numpy does (a member whose state
stops being finite is flagged by the status).

Exact shortcuts of the old kernel that keep (they are identities, not approximations): sin(2 atan u) =
2u / (1 + u^2); one exp shared by the slip stiffness and the Magic Formula; at zero slip ratio Fx = 0 and
G_yk = 1 (now a select). The longitudinal force law (:func:`longitudinal_demand`) and the slip demand of a
corner (:func:`_slip_ratio`) are separate pieces.

Constant tables (built once by ``BusModel``): ``corner`` (N_CORNER_ROWS, 4) per-corner values,
``matrices`` (N_MATRICES, 4, 4) the stroke maps, ``scalars`` (N_SCALARS,), ``tyre`` (N_TYRE,) the Magic
Formula coefficients (:func:`tyre_coefficients`), and the mass-matrix polynomial ``mass_rest`` (100,),
``lower_linear`` (4, 55), ``lower_quadratic`` (10, 55) over M's lower triangle for the generated solve
(:func:`lower_mass_tables`, once per BusModel, from the tables over M's stroke-dependent entries;
geometry.mass_matrix_polynomial).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ehers_common.noalias import NoAliasCompiler
from ehers_vehicle.elementary import atan4, atan16, exp, exp4, sincos, sincos4, sincos16
from ehers_vehicle.mass_solve import cholesky_solve, mass_lower

# --- rows of ``corner`` (each (4,), CORNERS order)
CX, CY, ZW, FRONT, MASS_U, PRELOAD, KT, CT, TYRES, DRIVE, RCZ, INVTRACK, CLEVER, BRAKE = range(14)
N_CORNER_ROWS = 14  # DRIVE: each corner's share of the drivetrain force; BRAKE: of the service-brake force
# --- ``matrices``: s @ BETA = sin(axle roll) per corner; s @ CONTACT_LAT / WHEEL_LAT = lateral shifts;
# AXLE_RT: per-corner lateral generalised force / track -> strokes; WHEEL_LAT_MASS: wheel carriers' lateral
# terms on the strokes; STIFFNESS, DAMPING: springs + anti-roll bars, passive dampers (bus._precompute)
BETA, CONTACT_LAT, WHEEL_LAT, AXLE_RT, WHEEL_LAT_MASS, STIFFNESS, DAMPING = range(7)
N_MATRICES = 7
# --- ``scalars``
(RADIUS, SPEED_GAIN, SPRUNG_MASS, IXX, IYY, IZZ, GRAVITY, STOP_K, BUMP, REBOUND, INTEGRAL_TIME, MAX_SLIP,
 LOW_SPEED, MAX_STEP, ROLL_LIMIT, PASSENGER_X, PASSENGER_Y, PASSENGER_Z, MAX_TRACTION, MAX_RETARD,
 MAX_BRAKE, HOLD_SPEED) = range(22)
N_SCALARS = 22  # MAX_TRACTION, MAX_RETARD, MAX_BRAKE (N), HOLD_SPEED (m/s): longitudinal_demand
# --- ``tyre``: Magic Formula coefficients (x and y side by side where both exist)
(FZ0, PKX1, PKX2, PKX3, PKY1_ABS, PKY2, SHAPE_X, SHAPE_Y, MU0_X, MU0_Y, MU1_X, MU1_Y, E0_X, E0_Y, E1_X, E1_Y,
 E2_X, RB1_X, RB1_Y, RB2_X, RB2_Y, RC_X, RC_Y, RE0_X, RE0_Y, RE1_X, RE1_Y) = range(27)
N_TYRE = 27

N_STATES = 21
N_SPEEDS = 10
#: columns of the output table (batch, N_OUTPUT_COLUMNS) that :func:`advance` fills (BusOutputs' fields)
OUT_TIME, OUT_STROKE, OUT_STROKE_RATE, OUT_TYRE_LOAD = 0, 1, 5, 9
OUT_ROLL, OUT_PITCH, OUT_YAW, OUT_OMEGA, OUT_EULER_RATES, OUT_SPECIFIC_FORCE = 13, 14, 15, 16, 19, 22
OUT_X, OUT_Y, OUT_FORWARD, OUT_LATERAL_SPEED, OUT_LATERAL_ACCELERATION = 25, 26, 27, 28, 29
N_OUTPUT_COLUMNS = 30

STATUS_OK, STATUS_ROLLOVER, STATUS_NUMERICAL_FAILURE = 0, 1, 2


def tyre_coefficients(tyre) -> np.ndarray:
    """The ``tyre`` table of a :class:`ehers_vehicle.tyre.TyreParameters` (friction scale applied to D)."""
    t = tyre
    table = np.zeros(N_TYRE)
    table[[FZ0, PKX1, PKX2, PKX3, PKY1_ABS, PKY2]] = [t.nominal_load_n, t.pkx1, t.pkx2, t.pkx3, abs(t.pky1), t.pky2]
    table[[SHAPE_X, SHAPE_Y]] = [t.pcx1, t.pcy1]
    table[[MU0_X, MU0_Y, MU1_X, MU1_Y]] = [t.pdx1 * t.friction_scale, t.pdy1 * t.friction_scale,
                                          t.pdx2 * t.friction_scale, t.pdy2 * t.friction_scale]
    table[[E0_X, E0_Y, E1_X, E1_Y, E2_X]] = [t.pex1, t.pey1, t.pex2, t.pey2, t.pex3]
    table[[RB1_X, RB1_Y, RB2_X, RB2_Y, RC_X, RC_Y]] = [t.rbx1, t.rby1, t.rbx2, t.rby2, t.rcx1, t.rcy1]
    table[[RE0_X, RE0_Y, RE1_X, RE1_Y]] = [t.rex1, t.rey1, t.rex2, t.rey2]
    return table


# ---------------------------------------------------------------------------------------------- tyre laws
# (branch-free: every ``a if c else b`` of a cheap value compiles to a select, the transcendentals are
# ehers_vehicle.elementary's, so a batch loop that inlines them vectorises)
@njit(cache=True, forceinline=True)
def vertical_force(deflection, deflection_rate, stiffness, damping):
    """Point-contact radial tyre: ``max(0, k d + c d')`` while d > 0, exactly 0 otherwise (tyre.vertical_force)."""
    force = stiffness * deflection + damping * deflection_rate
    force = force if force > 0.0 else 0.0
    return force if deflection > 0.0 else 0.0


@njit(cache=True, forceinline=True)
def _load_factor(load, tyres, t):
    """Per-tyre load and dFz = Fz / Fz0 - 1 of a corner with ``tyres`` tyres side by side."""
    per_tyre = (load if load > 0.0 else 0.0) / tyres
    return per_tyre, per_tyre / t[FZ0] - 1.0


@njit(cache=True, forceinline=True)
def longitudinal_slip_stiffness(load, tyres, t):
    """dFx/dkappa at kappa = 0 of a corner, Pacejka 2006 eq. (4.E15), load per tyre Fz/n."""
    per_tyre, dfz = _load_factor(load, tyres, t)
    return tyres * _tyre_stiffness_x(per_tyre, dfz, t)


@njit(cache=True, forceinline=True)
def _curves(b_times_slip, shape, curvature):
    """``C atan(B x - E (B x - atan(B x)))`` (Pacejka 2006, eq. 4.E4) of four curves side by side (4-tuples:
    :func:`ehers_vehicle.elementary.atan4`, the numbers of four separate evaluations)."""
    curves = (b_times_slip, shape, curvature)
    return _curve_angle(curves, atan4(_curve_outer(curves, atan4(b_times_slip))))


@njit(cache=True, forceinline=True)
def _curve_outer(curves, inner):
    """B x - E (B x - atan(B x)) of four curves ((B x, C, E) first in ``curves``) from atan(B x)."""
    b, c = curves[0], curves[2]
    return (b[0] - c[0] * (b[0] - inner[0]), b[1] - c[1] * (b[1] - inner[1]), b[2] - c[2] * (b[2] - inner[2]),
            b[3] - c[3] * (b[3] - inner[3]))


@njit(cache=True, forceinline=True)
def _curve_angle(curves, outer):
    """C atan(...) of four curves from the outer atan."""
    shape = curves[1]
    return shape[0] * outer[0], shape[1] * outer[1], shape[2] * outer[2], shape[3] * outer[3]


@njit(cache=True, forceinline=True)
def _minimum_one(value):
    return value if value < 1.0 else 1.0


@njit(cache=True, forceinline=True)
def _lateral_stiffness(fz, t):
    """Cornering stiffness K_ya = p_Ky1 Fz0 sin(2 atan(Fz / (p_Ky2 Fz0))) (Pacejka 2006, eq. 4.E25), with
    sin(2 atan u) = 2 u / (1 + u^2) (the same law, one division instead of two transcendentals)."""
    fz0 = t[FZ0]
    ratio = fz / (t[PKY2] * fz0)
    return t[PKY1_ABS] * fz0 * (2.0 * ratio / (1.0 + ratio * ratio))


@njit(cache=True, forceinline=True)
def _pure_lateral(fz, dfz, slip_angle, t):
    """Pure-slip Fy0(alpha) = D_y sin(curve) of one tyre (Pacejka 2006, eqs. 4.E19-4.E30, shifts zero): its
    (D_y, B_y alpha, E_y); :func:`_combined_forces` evaluates the curve."""
    peak_y = t[MU0_Y] + t[MU1_Y] * dfz
    peak_y = (peak_y if peak_y > 0.0 else 0.0) * fz
    curvature_y = _minimum_one(t[E0_Y] + (t[E1_Y] + 0.0 * dfz) * dfz)
    b_y = _lateral_stiffness(fz, t) / (t[SHAPE_Y] * (peak_y if peak_y > 1e-9 else 1e-9)) * slip_angle
    return peak_y, b_y, curvature_y


@njit(cache=True, forceinline=True)
def _curve_inputs(fz, dfz, stiffness_x, slip_angle, slip_ratio, t):
    """The four curves of a corner under combined slip (Fy0, Fx0, G_xa, G_yk: Pacejka 2006 eqs. 4.E9-4.E30,
    4.E50-4.E67) as (B x, C, E) 4-tuples for :func:`_curves`, and the peaks D_y, D_x, from one tyre's load
    ``fz``, dFz and longitudinal slip stiffness K_xk."""
    peak_y, b_y, curvature_y = _pure_lateral(fz, dfz, slip_angle, t)
    peak_x = t[MU0_X] + t[MU1_X] * dfz
    peak_x = (peak_x if peak_x > 0.0 else 0.0) * fz
    curvature_x = _minimum_one(t[E0_X] + (t[E1_X] + t[E2_X] * dfz) * dfz)
    b_x = stiffness_x / (t[SHAPE_X] * (peak_x if peak_x > 1e-9 else 1e-9)) * slip_ratio
    combined_x = t[RB1_X] / np.sqrt(1.0 + (t[RB2_X] * slip_ratio) ** 2)  # B cos(atan(r2 slip))
    combined_y = t[RB1_Y] / np.sqrt(1.0 + (t[RB2_Y] * slip_angle) ** 2)
    return ((b_y, b_x, combined_x * slip_angle, combined_y * slip_ratio),
            (t[SHAPE_Y], t[SHAPE_X], t[RC_X], t[RC_Y]),
            (curvature_y, curvature_x, _minimum_one(t[RE0_X] + t[RE1_X] * dfz),
             _minimum_one(t[RE0_Y] + t[RE1_Y] * dfz)),
            peak_y, peak_x)


@njit(cache=True, forceinline=True)
def _forces_of_curves(sines, cosines, peak_y, peak_x, slip_ratio, tyres):
    """(Fx, Fy) of a corner from the sines and cosines of its four curve angles (:func:`_curve_inputs`'
    order): Fy0 = D_y sin, Fx0 = D_x sin, G_xa and G_yk = cos, at least 0. At slip_ratio = 0 the law gives
    Fx = 0 (sin 0) and G_yk = 1 (cos 0) exactly; that case (a corner without longitudinal force) takes those
    values by a select."""
    pure_y, pure_x = peak_y * sines[0], peak_x * sines[1]
    weight_x, weight_y = cosines[2], cosines[3]
    weight_x = weight_x if weight_x > 0.0 else 0.0
    weight_y = weight_y if weight_y > 0.0 else 0.0
    pure = slip_ratio == 0.0
    return ((0.0 * pure_y) if pure else (tyres * weight_x * pure_x),
            (tyres * 1.0 * pure_y) if pure else (tyres * weight_y * pure_y))


@njit(cache=True, forceinline=True)
def _combined_forces(fz, dfz, stiffness_x, slip_angle, slip_ratio, tyres, t):
    """(Fx, Fy) of a corner under combined slip from one tyre's load ``fz``, dFz and longitudinal slip
    stiffness K_xk (:func:`magic_formula`): its four curves side by side (:func:`_curves`)."""
    b, shape, curvature, peak_y, peak_x = _curve_inputs(fz, dfz, stiffness_x, slip_angle, slip_ratio, t)
    sines, cosines = sincos4(_curves(b, shape, curvature))
    return _forces_of_curves(sines, cosines, peak_y, peak_x, slip_ratio, tyres)


@njit(cache=True, forceinline=True)
def _tyre_stiffness_x(fz, dfz, t):
    """One tyre's K_xk = Fz (p_Kx1 + p_Kx2 dFz) exp(p_Kx3 dFz) (Pacejka 2006, eq. 4.E15)."""
    return _stiffness_of_exp(fz, dfz, exp(t[PKX3] * dfz), t)


@njit(cache=True, forceinline=True)
def _stiffness_of_exp(fz, dfz, exp_value, t):
    """:func:`_tyre_stiffness_x` given its exp(p_Kx3 dFz)."""
    return fz * (t[PKX1] + t[PKX2] * dfz) * exp_value


@njit(cache=True, forceinline=True)
def magic_formula(load, slip_angle, slip_ratio, tyres, t):
    """(Fx, Fy) of a corner under combined slip, MF 2002 with the shifts zero (tyre.magic_formula_forces):
    pure slip Fx0(kappa), Fy0(alpha) (Pacejka 2006 eqs. 4.E9-4.E30), weighted by G_xa(alpha), G_yk(kappa)
    (eqs. 4.E50-4.E67); ``tyres`` identical tyres side by side give n F(Fz / n)."""
    fz, dfz = _load_factor(load, tyres, t)
    return _combined_forces(fz, dfz, _tyre_stiffness_x(fz, dfz, t), slip_angle, slip_ratio, tyres, t)


@njit(cache=True)
def tyre_forces_table(load, slip_angle, slip_ratio, tyres, t, fx, fy):
    """:func:`magic_formula` elementwise over 1-D arrays (tyre.magic_formula_forces)."""
    for i in range(load.shape[0]):
        fx[i], fy[i] = magic_formula(load[i], slip_angle[i], slip_ratio[i], tyres[i], t)


@njit(cache=True)
def slip_stiffness_table(load, tyres, t, out):
    """:func:`longitudinal_slip_stiffness` elementwise over 1-D arrays."""
    for i in range(load.shape[0]):
        out[i] = longitudinal_slip_stiffness(load[i], tyres[i], t)


@njit(cache=True)
def vertical_force_table(deflection, deflection_rate, stiffness, damping, out):
    """:func:`vertical_force` elementwise over 1-D arrays."""
    for i in range(deflection.shape[0]):
        out[i] = vertical_force(deflection[i], deflection_rate[i], stiffness[i], damping[i])


# ------------------------------------------------------------------------------------- equations of motion
@njit(cache=True, forceinline=True)
def _dot4(v, matrices, which, j):
    """(v @ matrices[which])[j] for a 4-tuple v and the 4 x 4 table ``which``."""
    return (v[0] * matrices[which, 0, j] + v[1] * matrices[which, 1, j]
            + v[2] * matrices[which, 2, j] + v[3] * matrices[which, 3, j])


@njit(cache=True, forceinline=True)
def longitudinal_demand(demand, forward_speed, scalars):
    """(drivetrain force, service-brake force) (N) of the PI controller's wheel-force ``demand`` (N)
    (docs/model.md section 6.11): the drivetrain (driven corners, DRIVE row) delivers the demand within
    [-MAX_RETARD, MAX_TRACTION]; a demand below -MAX_RETARD is completed by the service brakes on all four
    corners (BRAKE row, front/rear distribution), the total braking at most MAX_BRAKE. Braking forces oppose
    the motion: below HOLD_SPEED they scale by u / HOLD_SPEED (regularised Coulomb friction), so brakes hold
    a stopped bus instead of pushing it backwards. Above HOLD_SPEED, |demand| <= MAX_RETARD (the constant-speed
    ride) gives (demand, 0) exactly. Branch-free (the hold factor is a select; 1.0 when not braking)."""
    drive = min(max(demand, -scalars[MAX_RETARD]), scalars[MAX_TRACTION])
    brake = min(max(demand, -scalars[MAX_BRAKE]) - drive, 0.0)
    hold = min(max(forward_speed / scalars[HOLD_SPEED], -1.0), 1.0)
    hold = hold if demand < 0.0 else 1.0
    return drive * hold, brake * hold


@njit(cache=True, forceinline=True)
def _slip_ratio(share, tyres, tyre_stiffness_x, max_slip):
    """SLIP DEMAND of one corner (bus module docstring, quasi-steady slip): the corner's force ``share`` (its
    drivetrain plus service-brake part of :func:`longitudinal_demand`) over its tyres' longitudinal slip
    stiffness K_xk, clipped to +-max_slip; exactly 0 on a corner without force (share 0)."""
    ratio = min(max(share / max(tyres * tyre_stiffness_x, 1.0), -max_slip), max_slip)
    return ratio if share != 0.0 else 0.0


@njit(cache=True, forceinline=True)
def _corner_contact(j, x, stroke, stroke_rate, road_j, road_rate_j, c_steer, s_steer, kin, corner, matrices,
                    scalars, tyre):
    """One corner's first part (docs/model.md section 6): the contact point and its velocity, the tyre load,
    the tangent of the slip angle (v_lat / max(|v_long|, low speed), wheel axes) and the per-tyre load and
    dFz. :func:`derivative_of` runs the four corners' parts side by side: this, the transcendentals of all
    four (:func:`ehers_vehicle.elementary.atan4`, ``exp4``, ``atan16``, ``sincos16``), :func:`_corner_slip`,
    :func:`_corner_terms`."""
    vx, vy, vz, wx, wy, wz, r31, r32, r33, a01, a02, c_th, c_phi, s_phi, gbx, gby, gbz, wv_x, wv_y, wv_z = kin
    radius = scalars[RADIUS]
    cx = corner[CX, j]
    # contact points (undeformed tyre bottoms) and their velocity v + w x r + J s'
    sine_raw = _dot4(stroke, matrices, BETA, j)
    sine = min(max(sine_raw, -0.9), 0.9)
    cosine = np.sqrt(1.0 - sine * sine)
    cy = corner[CY, j] + _dot4(stroke, matrices, CONTACT_LAT, j)
    cz = corner[ZW, j] + stroke[j] - radius * cosine
    tan_beta = sine / cosine
    vcx = vx + wy * cz - wz * cy
    vcy = vy + wz * cx - wx * cz + _dot4(stroke_rate, matrices, CONTACT_LAT, j)
    vcz = vz + wx * cy - wy * cx + stroke_rate[j] + radius * tan_beta * _dot4(stroke_rate, matrices, BETA, j)
    deflection = road_j - (x[2] + r31 * cx + r32 * cy + r33 * cz)
    deflection_rate = road_rate_j - (r31 * vcx + r32 * vcy + r33 * vcz)
    fz = vertical_force(deflection, deflection_rate, corner[KT, j], corner[CT, j])
    # slip angle from the contact-point velocity in the yaw frame, in wheel axes
    level_x = c_th * vcx + a01 * vcy + a02 * vcz
    level_y = c_phi * vcy - s_phi * vcz
    front = corner[FRONT, j]
    c_d = 1.0 + (c_steer - 1.0) * front  # front wheels steer, rear ones do not
    s_d = s_steer * front
    v_long = c_d * level_x + s_d * level_y
    v_lat = c_d * level_y - s_d * level_x
    per_tyre, dfz = _load_factor(fz, corner[TYRES, j], tyre)
    return (sine_raw, cy, cz, tan_beta, deflection, fz, c_d, s_d, v_lat / max(np.abs(v_long), scalars[LOW_SPEED]),
            per_tyre, dfz)


@njit(cache=True, forceinline=True)
def _corner_slip(j, contact, slip_angle, exp_value, drive_force, brake_force, corner, scalars, tyre):
    """A corner's slip ratio (the SLIP DEMAND of its force share, :func:`_slip_ratio`) and the inputs of its
    four Magic Formula curves (:func:`_curve_inputs`) from :func:`_corner_contact`'s values, the slip angle
    and exp(p_Kx3 dFz) (one exp for the slip stiffness and the Magic Formula)."""
    per_tyre, dfz = contact[9], contact[10]
    tyres = corner[TYRES, j]
    share = corner[DRIVE, j] * drive_force + corner[BRAKE, j] * brake_force
    tyre_stiffness_x = _stiffness_of_exp(per_tyre, dfz, exp_value, tyre)
    tyre_stiffness_x = tyre_stiffness_x if share != 0.0 else 0.0
    slip_ratio = _slip_ratio(share, tyres, tyre_stiffness_x, scalars[MAX_SLIP])
    return _curve_inputs(per_tyre, dfz, tyre_stiffness_x, slip_angle, slip_ratio, tyre) + (slip_ratio,)


@njit(cache=True, forceinline=True)
def _corner_terms(j, stroke, stroke_rate, contact, fx_wheel, fy_wheel, kin, corner, matrices, scalars):
    """A corner's tyre forces (wheel axes) turned to body axes and their contributions to the body's
    generalised forces (f), the carriers' h terms and the stroke equation's lateral parts."""
    vx, vy, vz, wx, wy, wz, r31, r32, r33, a01, a02, c_th, c_phi, s_phi, gbx, gby, gbz, wv_x, wv_y, wv_z = kin
    sine_raw, cy, cz, tan_beta, deflection, fz, c_d, s_d = contact[:8]
    radius = scalars[RADIUS]
    cx = corner[CX, j]
    # tyre forces in body axes (A^T): vertical at the undeformed-tyre point, horizontal at the road contact
    flx = c_d * fx_wheel - s_d * fy_wheel
    fly = s_d * fx_wheel + c_d * fy_wheel
    fvx, fvy, fvz = r31 * fz, r32 * fz, r33 * fz
    fhx = c_th * flx
    fhy = a01 * flx + c_phi * fly
    fhz = a02 * flx - s_phi * fly
    pressed = max(deflection, 0.0)
    road_z = cz + pressed
    road_y = cy - pressed * sine_raw
    f = (fvx + fhx, fvy + fhy, fvz + fhz, cy * fvz - cz * fvy + road_y * fhz - road_z * fhy,
         cz * fvx - cx * fvz + road_z * fhx - cx * fhz, cx * (fvy + fhy) - cy * fvx - road_y * fhx)
    # strokes: lateral forces through the axle's roll about its roll centre
    lateral = (corner[CLEVER, j] * fvy + ((corner[RCZ, j] - road_z) * fhy
                                          + radius * tan_beta * (fvz + fhz)) * corner[INVTRACK, j])
    # wheel carriers (their gravity goes with their inertia: same partial velocities)
    wy_j = corner[CY, j] + _dot4(stroke, matrices, WHEEL_LAT, j)
    wz_j = corner[ZW, j] + stroke[j]
    ex = wy * wz_j - wz * wy_j
    ey = wz * cx - wx * wz_j + 2.0 * _dot4(stroke_rate, matrices, WHEEL_LAT, j)
    ez = wx * wy_j - wy * cx + 2.0 * stroke_rate[j]
    carrier_x = wv_x + wy * ez - wz * ey - gbx
    carrier_y = wv_y + wz * ex - wx * ez - gby
    carrier_z = wv_z + wx * ey - wy * ex - gbz
    mass = corner[MASS_U, j]
    mx, my, mz = mass * carrier_x, mass * carrier_y, mass * carrier_z
    h = (carrier_x * mass, carrier_y * mass, carrier_z * mass, wy_j * mz - wz_j * my, wz_j * mx - cx * mz,
         cx * my - wy_j * mx)
    return f, h, lateral, fvz + fhz, carrier_y, mz, fz


@njit(cache=True, forceinline=True)
def _add6(a, b):
    return a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3], a[4] + b[4], a[5] + b[5]


@njit(cache=True, forceinline=True)
def _drive_and_brake(speed_error, forward_speed, error_integral, scalars):
    """(drivetrain force, service-brake force) of the speed controller (PI on the speed error and its integral,
    :func:`longitudinal_demand`)."""
    return longitudinal_demand(scalars[SPEED_GAIN] * (speed_error + error_integral / scalars[INTEGRAL_TIME]),
                               forward_speed, scalars)


@njit(cache=True, forceinline=True)
def _tyre_forces(p_0, p_1, p_2, p_3, slip_atan, drive_force, brake_force, corner, scalars, tyre):
    """The four corners' (Fx, Fy) in wheel axes from :func:`_corner_contact`'s values and the slip angles'
    atans: the exps of the slip stiffness, the slip ratios, the sixteen Magic Formula curves side by side."""
    exps = exp4((tyre[PKX3] * p_0[10], tyre[PKX3] * p_1[10], tyre[PKX3] * p_2[10], tyre[PKX3] * p_3[10]))
    c_0 = _corner_slip(0, p_0, -slip_atan[0], exps[0], drive_force, brake_force, corner, scalars, tyre)
    c_1 = _corner_slip(1, p_1, -slip_atan[1], exps[1], drive_force, brake_force, corner, scalars, tyre)
    c_2 = _corner_slip(2, p_2, -slip_atan[2], exps[2], drive_force, brake_force, corner, scalars, tyre)
    c_3 = _corner_slip(3, p_3, -slip_atan[3], exps[3], drive_force, brake_force, corner, scalars, tyre)
    inner = atan16(c_0[0], c_1[0], c_2[0], c_3[0])
    outer = atan16(_curve_outer(c_0, inner[0]), _curve_outer(c_1, inner[1]), _curve_outer(c_2, inner[2]),
                   _curve_outer(c_3, inner[3]))
    trig = sincos16(_curve_angle(c_0, outer[0]), _curve_angle(c_1, outer[1]), _curve_angle(c_2, outer[2]),
                    _curve_angle(c_3, outer[3]))
    fx_0, fy_0 = _forces_of_curves(trig[0][0], trig[0][1], c_0[3], c_0[4], c_0[5], corner[TYRES, 0])
    fx_1, fy_1 = _forces_of_curves(trig[1][0], trig[1][1], c_1[3], c_1[4], c_1[5], corner[TYRES, 1])
    fx_2, fy_2 = _forces_of_curves(trig[2][0], trig[2][1], c_2[3], c_2[4], c_2[5], corner[TYRES, 2])
    fx_3, fy_3 = _forces_of_curves(trig[3][0], trig[3][1], c_3[3], c_3[4], c_3[5], corner[TYRES, 3])
    return (fx_0, fy_0), (fx_1, fy_1), (fx_2, fy_2), (fx_3, fy_3)


@njit(cache=True, forceinline=True)
def _tyre_forces_rolling_front(p_0, p_1, p_2, p_3, slip_atan, drive_force, brake_force, corner, scalars, tyre):
    """:func:`_tyre_forces` when the front corners (0 and 2) have no longitudinal force (share exactly 0: slip
    ratio 0): their Fx = 0 and G_yk = 1 exactly (:func:`_forces_of_curves`' select), so only their pure lateral
    curve is evaluated (the same operations: the same numbers), with the rear corners' eight curves."""
    exps = exp4((tyre[PKX3] * p_1[10], tyre[PKX3] * p_3[10], tyre[PKX3] * p_0[10], tyre[PKX3] * p_2[10]))
    c_1 = _corner_slip(1, p_1, -slip_atan[1], exps[0], drive_force, brake_force, corner, scalars, tyre)
    c_3 = _corner_slip(3, p_3, -slip_atan[3], exps[1], drive_force, brake_force, corner, scalars, tyre)
    peak_0, b_0, curvature_0 = _pure_lateral(p_0[9], p_0[10], -slip_atan[0], tyre)
    peak_2, b_2, curvature_2 = _pure_lateral(p_2[9], p_2[10], -slip_atan[2], tyre)
    front = ((b_0, b_2, 0.0, 0.0), (tyre[SHAPE_Y], tyre[SHAPE_Y], 0.0, 0.0), (curvature_0, curvature_2, 0.0, 0.0))
    inner = atan16(c_1[0], c_3[0], front[0], front[0])
    front_outer = _curve_outer(front, inner[2])  # (the repeated group and the zero lanes compile away)
    outer = atan16(_curve_outer(c_1, inner[0]), _curve_outer(c_3, inner[1]), front_outer, front_outer)
    angles = _curve_angle(front, outer[2])
    trig = sincos16(_curve_angle(c_1, outer[0]), _curve_angle(c_3, outer[1]), angles, angles)
    pure_0, pure_2 = peak_0 * trig[2][0][0], peak_2 * trig[2][0][1]
    tyres_0, tyres_2 = corner[TYRES, 0], corner[TYRES, 2]
    return ((0.0 * pure_0, tyres_0 * 1.0 * pure_0),
            _forces_of_curves(trig[0][0], trig[0][1], c_1[3], c_1[4], c_1[5], corner[TYRES, 1]),
            (0.0 * pure_2, tyres_2 * 1.0 * pure_2),
            _forces_of_curves(trig[1][0], trig[1][1], c_3[3], c_3[4], c_3[5], corner[TYRES, 3]))


@njit(cache=True, forceinline=True)
def derivative_of(x, road, road_rate, damper_force, steer, speed_setpoint, corner, matrices, scalars, tyre,
                  mass_rest, mass_lower_linear, mass_lower_quadratic, rolling_front=None):
    """State derivative (21-tuple) of one bus (docs/model.md section 6; bus module docstring: Kane's
    M(s) u' = Q - h(s, u)) from its state x (21-tuple) and inputs (4-tuples road, road_rate, damper_force;
    steer, speed setpoint), plus the tyre loads (4), gravity in body axes (3) and generalised accelerations
    (10) the outputs need. Straight-line scalar code (selects, no calls, no memory but the constant tables):
    :func:`advance`'s batch loop inlines it and vectorises over the members. ``rolling_front`` (None, or True
    when the caller knows that the front corners' longitudinal force shares are exactly 0: no drive on them,
    no service brake) compiles the variant that skips their longitudinal curves (:func:`_tyre_forces_rolling_front`:
    the same numbers)."""
    stroke = (x[6], x[7], x[8], x[9])
    stroke_rate = (x[16], x[17], x[18], x[19])
    vx, vy, vz = x[10], x[11], x[12]
    wx, wy, wz = x[13], x[14], x[15]
    s_phi, c_phi = sincos(x[3])
    s_th, c_th = sincos(x[4])
    # A = Ry(pitch) Rx(roll) (body -> yaw frame); its third row (r31, r32, r33) is R's
    a01, a02 = s_th * s_phi, s_th * c_phi
    r31, r32, r33 = -s_th, c_th * s_phi, c_th * c_phi
    gravity = scalars[GRAVITY]
    gbx, gby, gbz = -gravity * r31, -gravity * r32, -gravity * r33  # A^T (0, 0, -g)
    s_steer, c_steer = sincos(steer)  # (exactly 0 and 1 at zero steer)
    speed_error = speed_setpoint - x[10]
    drive_force, brake_force = _drive_and_brake(speed_error, x[10], x[20], scalars)
    wv_x, wv_y, wv_z = wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx
    kin = (vx, vy, vz, wx, wy, wz, r31, r32, r33, a01, a02, c_th, c_phi, s_phi, gbx, gby, gbz, wv_x, wv_y, wv_z)
    # the four corners side by side: contact and load, then the transcendentals of all four together
    p_0 = _corner_contact(0, x, stroke, stroke_rate, road[0], road_rate[0], c_steer, s_steer, kin, corner, matrices,
                          scalars, tyre)
    p_1 = _corner_contact(1, x, stroke, stroke_rate, road[1], road_rate[1], c_steer, s_steer, kin, corner, matrices,
                          scalars, tyre)
    p_2 = _corner_contact(2, x, stroke, stroke_rate, road[2], road_rate[2], c_steer, s_steer, kin, corner, matrices,
                          scalars, tyre)
    p_3 = _corner_contact(3, x, stroke, stroke_rate, road[3], road_rate[3], c_steer, s_steer, kin, corner, matrices,
                          scalars, tyre)
    slip_atan = atan4((p_0[8], p_1[8], p_2[8], p_3[8]))
    if rolling_front is None:
        forces = _tyre_forces(p_0, p_1, p_2, p_3, slip_atan, drive_force, brake_force, corner, scalars, tyre)
    else:
        forces = _tyre_forces_rolling_front(p_0, p_1, p_2, p_3, slip_atan, drive_force, brake_force, corner,
                                            scalars, tyre)
    (fx_0, fy_0), (fx_1, fy_1), (fx_2, fy_2), (fx_3, fy_3) = forces
    f_0, h_0, lat_0, q_0, cl_0, cs_0, fz_0 = _corner_terms(0, stroke, stroke_rate, p_0, fx_0, fy_0, kin, corner,
                                                           matrices, scalars)
    f_1, h_1, lat_1, q_1, cl_1, cs_1, fz_1 = _corner_terms(1, stroke, stroke_rate, p_1, fx_1, fy_1, kin, corner,
                                                           matrices, scalars)
    f_2, h_2, lat_2, q_2, cl_2, cs_2, fz_2 = _corner_terms(2, stroke, stroke_rate, p_2, fx_2, fy_2, kin, corner,
                                                           matrices, scalars)
    f_3, h_3, lat_3, q_3, cl_3, cs_3, fz_3 = _corner_terms(3, stroke, stroke_rate, p_3, fx_3, fy_3, kin, corner,
                                                           matrices, scalars)
    zero6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    f = _add6(_add6(_add6(_add6(zero6, f_0), f_1), f_2), f_3)  # tyre-force sums of the body's generalised forces
    h = _add6(_add6(_add6(_add6(zero6, h_0), h_1), h_2), h_3)  # wheel carriers' h (Kane: sum_i m_i V_i^T (c_i - g))
    lateral = (lat_0, lat_1, lat_2, lat_3)
    carrier_lateral = (cl_0, cl_1, cl_2, cl_3)
    carrier_stroke = (cs_0, cs_1, cs_2, cs_3)
    q_tyre = (q_0, q_1, q_2, q_3)
    m_s = scalars[SPRUNG_MASS]
    ix, iy, iz = scalars[IXX], scalars[IYY], scalars[IZZ]
    h0 = h[0] + m_s * wv_x
    h1 = h[1] + m_s * wv_y
    h2 = h[2] + m_s * wv_z
    h3 = h[3] + (iz - iy) * wy * wz
    h4 = h[4] + (ix - iz) * wz * wx
    h5 = h[5] + (iy - ix) * wx * wy
    stop_k, bump, rebound = scalars[STOP_K], scalars[BUMP], scalars[REBOUND]
    q = (-h0 + (f[0] + m_s * gbx), -h1 + (f[1] + m_s * gby), -h2 + (f[2] + m_s * gbz), -h3 + f[3], -h4 + f[4],
         -h5 + f[5],
         _stroke_force(0, stroke, stroke_rate, q_tyre, lateral, carrier_lateral, carrier_stroke, damper_force,
                       stop_k, bump, rebound, corner, matrices),
         _stroke_force(1, stroke, stroke_rate, q_tyre, lateral, carrier_lateral, carrier_stroke, damper_force,
                       stop_k, bump, rebound, corner, matrices),
         _stroke_force(2, stroke, stroke_rate, q_tyre, lateral, carrier_lateral, carrier_stroke, damper_force,
                       stop_k, bump, rebound, corner, matrices),
         _stroke_force(3, stroke, stroke_rate, q_tyre, lateral, carrier_lateral, carrier_stroke, damper_force,
                       stop_k, bump, rebound, corner, matrices))
    # inertia (Kane): M(s) u' = Q - h(s, u)
    acceleration = cholesky_solve(mass_lower(stroke[0], stroke[1], stroke[2], stroke[3], mass_rest,
                                             mass_lower_linear, mass_lower_quadratic), q)
    cg_level_x = c_th * vx + a01 * vy + a02 * vz
    cg_level_y = c_phi * vy - s_phi * vz
    s_psi, c_psi = sincos(x[5])
    # Z-Y-X Euler-angle rates from the body rates
    yaw_part = wy * s_phi + wz * c_phi
    a = acceleration
    derivative = (c_psi * cg_level_x - s_psi * cg_level_y, s_psi * cg_level_x + c_psi * cg_level_y,
                  r31 * vx + r32 * vy + r33 * vz, wx + s_th / c_th * yaw_part, wy * c_phi - wz * s_phi,
                  yaw_part / c_th, x[16], x[17], x[18], x[19], a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8],
                  a[9], speed_error)
    return derivative, (fz_0, fz_1, fz_2, fz_3), (gbx, gby, gbz), acceleration


@njit(cache=True, forceinline=True)
def _stroke_force(j, stroke, stroke_rate, q_tyre, lateral, carrier_lateral, carrier_stroke, damper_force, stop_k,
                  bump, rebound, corner, matrices):
    """Generalised force on stroke j: tyre and lateral terms, preload, springs and anti-roll bars, passive
    damper, bump/rebound stops, the external damper force, minus the carriers' h term."""
    h_stroke = carrier_stroke[j] + _dot4(carrier_lateral, matrices, WHEEL_LAT_MASS, j)
    stop = stop_k * (max(stroke[j] - bump, 0.0) + min(stroke[j] + rebound, 0.0))
    return -h_stroke + (q_tyre[j] + _dot4(lateral, matrices, AXLE_RT, j) - corner[PRELOAD, j]
                        - _dot4(stroke, matrices, STIFFNESS, j)
                        - _dot4(stroke_rate, matrices, DAMPING, j) - stop - damper_force[j])
# --------------------------------------------------------------------------------- the vectorised batch step
@njit(cache=True, forceinline=True)
def _load21(rows, b):
    return (rows[0][b], rows[1][b], rows[2][b], rows[3][b], rows[4][b], rows[5][b], rows[6][b], rows[7][b],
            rows[8][b], rows[9][b], rows[10][b], rows[11][b], rows[12][b], rows[13][b], rows[14][b], rows[15][b],
            rows[16][b], rows[17][b], rows[18][b], rows[19][b], rows[20][b])


@njit(cache=True, forceinline=True)
def _store21(rows, b, values):
    rows[0][b] = values[0]
    rows[1][b] = values[1]
    rows[2][b] = values[2]
    rows[3][b] = values[3]
    rows[4][b] = values[4]
    rows[5][b] = values[5]
    rows[6][b] = values[6]
    rows[7][b] = values[7]
    rows[8][b] = values[8]
    rows[9][b] = values[9]
    rows[10][b] = values[10]
    rows[11][b] = values[11]
    rows[12][b] = values[12]
    rows[13][b] = values[13]
    rows[14][b] = values[14]
    rows[15][b] = values[15]
    rows[16][b] = values[16]
    rows[17][b] = values[17]
    rows[18][b] = values[18]
    rows[19][b] = values[19]
    rows[20][b] = values[20]


@njit(cache=True, forceinline=True)
def _rows21(array, first):
    """Rows first .. first + 20 of a 2-D array as a tuple of 1-D arrays (the state's structure of arrays)."""
    return (array[first + 0], array[first + 1], array[first + 2], array[first + 3], array[first + 4],
            array[first + 5], array[first + 6], array[first + 7], array[first + 8], array[first + 9],
            array[first + 10], array[first + 11], array[first + 12], array[first + 13], array[first + 14],
            array[first + 15], array[first + 16], array[first + 17], array[first + 18], array[first + 19],
            array[first + 20])


@njit(cache=True, forceinline=True)
def _output_rows(array, first):
    """Rows first .. first + N_OUTPUT_ROWS - 1 (the outputs of :func:`_output_values`)."""
    return (array[first], array[first + 1], array[first + 2], array[first + 3], array[first + 4],
            array[first + 5], array[first + 6], array[first + 7], array[first + 8], array[first + 9],
            array[first + 10])


@njit(cache=True, forceinline=True)
def _rows4(array, first):
    return (array[first], array[first + 1], array[first + 2], array[first + 3])


@njit(cache=True, forceinline=True)
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, forceinline=True)
def _output_values(x, k1, tyre_load, gravity_body, acceleration, scalars):
    """The outputs at t_k that are not state values (OUTPUT_ROWS order): tyre loads (4), Euler-angle rates
    (3), specific force at the passenger point in body axes (3, REP-145, gravity included) and the CG's
    lateral acceleration in the yaw frame."""
    px, py, pz = scalars[PASSENGER_X], scalars[PASSENGER_Y], scalars[PASSENGER_Z]
    wx, wy, wz = x[13], x[14], x[15]
    c0, c1, c2 = _cross(wx, wy, wz, x[10], x[11], x[12])
    cg0, cg1, cg2 = acceleration[0] + c0, acceleration[1] + c1, acceleration[2] + c2
    t0, t1, t2 = _cross(acceleration[3], acceleration[4], acceleration[5], px, py, pz)
    u0, u1, u2 = _cross(wx, wy, wz, px, py, pz)
    n0, n1, n2 = _cross(wx, wy, wz, u0, u1, u2)
    s_roll, c_roll = sincos(x[3])
    return (tyre_load[0], tyre_load[1], tyre_load[2], tyre_load[3], k1[3], k1[4], k1[5],
            cg0 + t0 + n0 - gravity_body[0], cg1 + t1 + n1 - gravity_body[1], cg2 + t2 + n2 - gravity_body[2],
            c_roll * cg1 - s_roll * cg2)


#: the output columns :func:`_output_values` gives, in its order (the others are state values and the time)
OUTPUT_ROWS = (OUT_TYRE_LOAD, OUT_TYRE_LOAD + 1, OUT_TYRE_LOAD + 2, OUT_TYRE_LOAD + 3, OUT_EULER_RATES,
               OUT_EULER_RATES + 1, OUT_EULER_RATES + 2, OUT_SPECIFIC_FORCE, OUT_SPECIFIC_FORCE + 1,
               OUT_SPECIFIC_FORCE + 2, OUT_LATERAL_ACCELERATION)
N_OUTPUT_ROWS = len(OUTPUT_ROWS)


@njit(cache=True, forceinline=True)
def _store_outputs(rows, b, values):
    rows[0][b] = values[0]
    rows[1][b] = values[1]
    rows[2][b] = values[2]
    rows[3][b] = values[3]
    rows[4][b] = values[4]
    rows[5][b] = values[5]
    rows[6][b] = values[6]
    rows[7][b] = values[7]
    rows[8][b] = values[8]
    rows[9][b] = values[9]
    rows[10][b] = values[10]


@njit(cache=True, forceinline=True)
def _axpy21(x, c, k):
    """x + c k of two 21-tuples (an RK4 stage's state or sum)."""
    return (x[0] + c * k[0], x[1] + c * k[1], x[2] + c * k[2], x[3] + c * k[3], x[4] + c * k[4], x[5] + c * k[5],
            x[6] + c * k[6], x[7] + c * k[7], x[8] + c * k[8], x[9] + c * k[9], x[10] + c * k[10], x[11] + c * k[11],
            x[12] + c * k[12], x[13] + c * k[13], x[14] + c * k[14], x[15] + c * k[15], x[16] + c * k[16],
            x[17] + c * k[17], x[18] + c * k[18], x[19] + c * k[19], x[20] + c * k[20])


@njit(cache=True, forceinline=True)
def _add21(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3], a[4] + b[4], a[5] + b[5], a[6] + b[6], a[7] + b[7],
            a[8] + b[8], a[9] + b[9], a[10] + b[10], a[11] + b[11], a[12] + b[12], a[13] + b[13], a[14] + b[14],
            a[15] + b[15], a[16] + b[16], a[17] + b[17], a[18] + b[18], a[19] + b[19], a[20] + b[20])


@njit(cache=True, error_model="numpy", pipeline_class=NoAliasCompiler)
def _derivative_lanes(lo, hi, x_in, q, rate, force, steer, setpoint, k_out, outputs, corner, matrices, scalars,
                      tyre, mass_rest, lower_linear, lower_quadratic, rolling_front):
    """One RK4 stage of members lo .. hi - 1: the derivative at the state rows ``x_in`` and road rows ``q``
    (tuples of 1-D arrays, batch innermost) into ``k_out``, the outputs there into ``outputs`` (the caller
    passes scratch rows for the stages whose outputs it does not keep: no branch in the loop). The loop over
    members is straight-line code: LLVM vectorises it (AVX2: 4 members per ymm register), and its remainder
    iterations round exactly as the vector ones (no contraction, explicit FMAs only;
    tests/test_vehicle_kernels_simd.py). The ONE copy of :func:`derivative_of` that :func:`advance` compiles
    (the stages run one after another over the batch, not inlined four times in one loop: a quarter of the
    code for LLVM, whose compile time grew faster than the function's size). Two specialisations:
    ``rolling_front`` None (general) or True (:func:`derivative_of`; :func:`_stage` picks)."""
    for b in range(np.uint64(lo), np.uint64(hi)):  # (unsigned: no negative-index wraparound per lane)
        x = _load21(x_in, b)
        f = (force[0][b], force[1][b], force[2][b], force[3][b])
        r = (rate[0][b], rate[1][b], rate[2][b], rate[3][b])
        road = (q[0][b], q[1][b], q[2][b], q[3][b])
        k, tyre_load, gravity_body, acceleration = derivative_of(x, road, r, f, steer[b], setpoint[b], corner,
                                                                 matrices, scalars, tyre, mass_rest,
                                                                 lower_linear, lower_quadratic, rolling_front)
        _store21(k_out, b, k)
        _store_outputs(outputs, b, _output_values(x, k, tyre_load, gravity_body, acceleration, scalars))


@njit(cache=True)
def _front_rolls(lo, hi, x_in, setpoint, corner, scalars):
    """True when no member lo .. hi - 1 of the stage state ``x_in`` has a longitudinal force on a front corner
    (its share of the drivetrain and service-brake forces exactly 0, computed as :func:`derivative_of` does):
    then :func:`_tyre_forces_rolling_front` gives every member's numbers (never for a front-driven bus)."""
    for b in range(np.uint64(lo), np.uint64(hi)):
        drive_force, brake_force = _drive_and_brake(setpoint[b] - x_in[10][b], x_in[10][b], x_in[20][b], scalars)
        for j in (0, 2):
            if corner[DRIVE, j] * drive_force + corner[BRAKE, j] * brake_force != 0.0:
                return False
    return True


@njit(cache=True)
def _stage(lo, hi, x_in, q, rate, force, steer, setpoint, k_out, outputs, corner, matrices, scalars, tyre,
           mass_rest, lower_linear, lower_quadratic):
    """One RK4 stage of members lo .. hi - 1 (:func:`_derivative_lanes`), in its rolling-front variant when
    :func:`_front_rolls` allows it (a constant-speed ride: no brake, rear-axle drive)."""
    if _front_rolls(lo, hi, x_in, setpoint, corner, scalars):
        _derivative_lanes(lo, hi, x_in, q, rate, force, steer, setpoint, k_out, outputs, corner, matrices, scalars,
                          tyre, mass_rest, lower_linear, lower_quadratic, True)
    else:
        _derivative_lanes(lo, hi, x_in, q, rate, force, steer, setpoint, k_out, outputs, corner, matrices, scalars,
                          tyre, mass_rest, lower_linear, lower_quadratic, None)


@njit(cache=True, pipeline_class=NoAliasCompiler)
def _road_lanes(lo, hi, road, rate, offset, h, start, mid, end):
    """The road of a substep [t + offset, t + offset + h] (linear in time): at its start, middle and end."""
    for b in range(np.uint64(lo), np.uint64(hi)):  # (unsigned: no negative-index wraparound per lane)
        for j in range(4):
            value = road[j][b] + rate[j][b] * offset
            start[j][b] = value
            mid[j][b] = value + rate[j][b] * (0.5 * h)
            end[j][b] = value + rate[j][b] * h


@njit(cache=True, pipeline_class=NoAliasCompiler)
def _first_combine(lo, hi, x_in, k, total, c, stage):
    """After RK4's k1: the sum starts at k1, the next stage's state is x + c k1."""
    for b in range(np.uint64(lo), np.uint64(hi)):  # (unsigned: no negative-index wraparound per lane)
        k_b = _load21(k, b)
        _store21(total, b, k_b)
        _store21(stage, b, _axpy21(_load21(x_in, b), c, k_b))


@njit(cache=True, pipeline_class=NoAliasCompiler)
def _middle_combine(lo, hi, x_in, k, total, c, stage):
    """After k2 or k3: sum + 2 k (the order of k1 + 2 k2 + 2 k3 + k4), the next stage's state x + c k."""
    for b in range(np.uint64(lo), np.uint64(hi)):  # (unsigned: no negative-index wraparound per lane)
        k_b = _load21(k, b)
        _store21(total, b, _axpy21(_load21(total, b), 2.0, k_b))
        _store21(stage, b, _axpy21(_load21(x_in, b), c, k_b))


@njit(cache=True, pipeline_class=NoAliasCompiler)
def _last_combine(lo, hi, x_in, k, total, h, x_out):
    """After k4: x + h / 6 (k1 + 2 k2 + 2 k3 + k4)."""
    for b in range(np.uint64(lo), np.uint64(hi)):  # (unsigned: no negative-index wraparound per lane)
        _store21(x_out, b, _axpy21(_load21(x_in, b), h / 6.0, _add21(_load21(total, b), _load21(k, b))))


@njit(cache=True)
def _rk4_substep(lo, hi, x_in, x_out, road, rate, force, steer, setpoint, outputs, offset, h, rows, corner,
                 matrices, scalars, tyre, mass_rest, lower_linear, lower_quadratic):
    """One classical RK4 substep [t + offset, t + offset + h] of members lo .. hi - 1 (damper force and steer
    held, road linear) from the rows ``x_in`` to ``x_out``, the outputs at its start into ``outputs``; each
    stage one pass of :func:`_derivative_lanes` over the members. ``rows`` = (k, sum, stage, start, mid, end,
    scratch outputs): the work rows."""
    k, total, stage, start, mid, end, scratch = rows
    _road_lanes(lo, hi, road, rate, offset, h, start, mid, end)
    _stage(lo, hi, x_in, start, rate, force, steer, setpoint, k, outputs, corner, matrices, scalars, tyre,
           mass_rest, lower_linear, lower_quadratic)
    _first_combine(lo, hi, x_in, k, total, 0.5 * h, stage)
    _stage(lo, hi, stage, mid, rate, force, steer, setpoint, k, scratch, corner, matrices, scalars, tyre,
           mass_rest, lower_linear, lower_quadratic)
    _middle_combine(lo, hi, x_in, k, total, 0.5 * h, stage)
    _stage(lo, hi, stage, mid, rate, force, steer, setpoint, k, scratch, corner, matrices, scalars, tyre,
           mass_rest, lower_linear, lower_quadratic)
    _middle_combine(lo, hi, x_in, k, total, h, stage)
    _stage(lo, hi, stage, end, rate, force, steer, setpoint, k, scratch, corner, matrices, scalars, tyre,
           mass_rest, lower_linear, lower_quadratic)
    _last_combine(lo, hi, x_in, k, total, h, x_out)


@njit(cache=True, error_model="numpy")
def _member_derivative(x, road, road_rate, damper_force, steer, speed_setpoint, corner, matrices, scalars, tyre,
                       mass_rest, lower_linear, lower_quadratic):
    """:func:`derivative_of` as a function of its own (not inlined): the one scalar copy, which the
    member-by-member RK4 (:func:`_member_substeps`) calls four times per substep and :func:`evaluate` once."""
    return derivative_of(x, road, road_rate, damper_force, steer, speed_setpoint, corner, matrices, scalars, tyre,
                         mass_rest, lower_linear, lower_quadratic)


@njit(cache=True, error_model="numpy")
def _member_substeps(b, values, road, road_rate, damper_force, steer, speed_setpoint, substeps, h, want_step, soa,
                     final, corner, matrices, scalars, tyre, mass_rest, lower_linear, lower_quadratic):
    """Member b's RK4 substeps (or, without ``want_step``, its derivative at t_k only) as scalar code: the
    operations of :func:`_rk4_substep`'s passes in their order (the road of :func:`_road_lanes`, the sums of
    the combines), so the numbers are the lanes' to the bit; the outputs at t_k into the rows at _OUT, the
    state at t_k + dt into the rows at ``final`` of ``soa`` (where :func:`advance` reads the lanes')."""
    x = _load21_row(values[b])
    rate = (road_rate[b, 0], road_rate[b, 1], road_rate[b, 2], road_rate[b, 3])
    force = (damper_force[b, 0], damper_force[b, 1], damper_force[b, 2], damper_force[b, 3])
    q = (road[b, 0], road[b, 1], road[b, 2], road[b, 3])
    steer_b, setpoint_b = steer[b], speed_setpoint[b]
    for substep in range(substeps):
        offset = substep * h
        start = (q[0] + rate[0] * offset, q[1] + rate[1] * offset, q[2] + rate[2] * offset, q[3] + rate[3] * offset)
        k1, tyre_load, gravity_body, acceleration = _member_derivative(
            x, start, rate, force, steer_b, setpoint_b, corner, matrices, scalars, tyre, mass_rest, lower_linear,
            lower_quadratic)
        if substep == 0:
            out = _output_values(x, k1, tyre_load, gravity_body, acceleration, scalars)
            for i in range(N_OUTPUT_ROWS):
                soa[_OUT + i, b] = out[i]
        if not want_step:
            return
        half = 0.5 * h
        mid = (start[0] + rate[0] * half, start[1] + rate[1] * half, start[2] + rate[2] * half,
               start[3] + rate[3] * half)
        end = (start[0] + rate[0] * h, start[1] + rate[1] * h, start[2] + rate[2] * h, start[3] + rate[3] * h)
        k = _member_derivative(_axpy21(x, half, k1), mid, rate, force, steer_b, setpoint_b, corner, matrices, scalars,
                               tyre, mass_rest, lower_linear, lower_quadratic)[0]
        total = _axpy21(k1, 2.0, k)
        k = _member_derivative(_axpy21(x, half, k), mid, rate, force, steer_b, setpoint_b, corner, matrices, scalars,
                               tyre, mass_rest, lower_linear, lower_quadratic)[0]
        total = _axpy21(total, 2.0, k)
        k = _member_derivative(_axpy21(x, h, k), end, rate, force, steer_b, setpoint_b, corner, matrices, scalars,
                               tyre, mass_rest, lower_linear, lower_quadratic)[0]
        x = _axpy21(x, h / 6.0, _add21(total, k))
    for i in range(N_STATES):
        soa[final + i, b] = x[i]


#: Batches below this size go member by member (:func:`_member_substeps`): with fewer members than a vector
#: holds, the structure-of-arrays passes cost more than they give (batch 1: 10.5 us per step in lanes
#: against 6 us for the scalar member; from 4 members on the lanes win).
LANES_MIN_BATCH = 2

N_LOWER = N_SPEEDS * (N_SPEEDS + 1) // 2


def lower_mass_tables(mass_linear, mass_quadratic, mass_index):
    """The mass polynomial's linear (4, 55) and quadratic (10, 55) tables over M's lower triangle (row by
    row, :mod:`ehers_vehicle.mass_solve`) from the tables over its varying entries (flat ``mass_index``):
    built once by BusModel (plain numpy; the kernels read the result)."""
    linear = np.zeros((4, N_LOWER))
    quadratic = np.zeros((10, N_LOWER))
    for entry, flat in enumerate(np.asarray(mass_index, dtype=np.int64)):
        i, j = int(flat) // N_SPEEDS, int(flat) % N_SPEEDS
        if i >= j:
            e = i * (i + 1) // 2 + j
            linear[:, e] = mass_linear[:, entry]
            quadratic[:, e] = mass_quadratic[:, entry]
    return linear, quadratic


#: rows of the structure-of-arrays work space that :func:`advance` lays over ``work`` (batch innermost)
_XA, _XB, _ROAD, _RATE, _FORCE, _STEER, _SETPOINT, _OUT = 0, 21, 42, 46, 50, 54, 55, 56
# the RK4 stages' rows (_rk4_substep): k, the sum, the stage state, the road at start / middle / end, scratch
_K, _SUM, _STAGE = _OUT + N_OUTPUT_ROWS, _OUT + N_OUTPUT_ROWS + 21, _OUT + N_OUTPUT_ROWS + 42
_Q_START, _Q_MID, _Q_END, _SCRATCH = _STAGE + 21, _STAGE + 25, _STAGE + 29, _STAGE + 33
N_SOA_ROWS = _SCRATCH + N_OUTPUT_ROWS
N_WORK = N_SOA_ROWS  # per-member work space of advance (the callers allocate (batch, N_WORK))


@njit(cache=True)
def _lanes(values, road, road_rate, damper_force, steer, speed_setpoint, substeps, h, want_step, soa, corner,
           matrices, scalars, tyre, mass_rest, lower_linear, lower_quadratic):
    """The batch's substeps (or, without ``want_step``, its derivative at t_k only) as structure-of-arrays
    passes over the rows of ``soa`` (:func:`_rk4_substep`): the inputs copied in, the outputs at t_k left in
    the rows at _OUT, the state at t_k + dt in the rows at _XB (odd substeps) or _XA."""
    batch = values.shape[0]
    for b in range(batch):
        for i in range(N_STATES):
            soa[_XA + i, b] = values[b, i]
        for j in range(4):
            soa[_ROAD + j, b] = road[b, j]
            soa[_RATE + j, b] = road_rate[b, j]
            soa[_FORCE + j, b] = damper_force[b, j]
        soa[_STEER, b] = steer[b]
        soa[_SETPOINT, b] = speed_setpoint[b]
    xa, xb = _rows21(soa, _XA), _rows21(soa, _XB)
    road_rows, rate_rows, force_rows = _rows4(soa, _ROAD), _rows4(soa, _RATE), _rows4(soa, _FORCE)
    out_rows = _output_rows(soa, _OUT)
    rows = (_rows21(soa, _K), _rows21(soa, _SUM), _rows21(soa, _STAGE), _rows4(soa, _Q_START), _rows4(soa, _Q_MID),
            _rows4(soa, _Q_END), _output_rows(soa, _SCRATCH))
    if want_step:
        for substep in range(substeps):
            source, target = (xa, xb) if substep % 2 == 0 else (xb, xa)
            _rk4_substep(0, batch, source, target, road_rows, rate_rows, force_rows, soa[_STEER], soa[_SETPOINT],
                         out_rows if substep == 0 else rows[6], substep * h, h, rows, corner, matrices, scalars,
                         tyre, mass_rest, lower_linear, lower_quadratic)
    else:
        start = rows[3]
        _road_lanes(0, batch, road_rows, rate_rows, 0.0, 0.0, start, rows[4], rows[5])
        _stage(0, batch, xa, start, rate_rows, force_rows, soa[_STEER], soa[_SETPOINT], rows[0], out_rows, corner,
               matrices, scalars, tyre, mass_rest, lower_linear, lower_quadratic)


@njit(cache=True, error_model="numpy")
def advance(values, time_s, status, event_time_s, road, road_rate, damper_force, steer, speed_setpoint, dt,
            want_outputs, want_step, corner, matrices, scalars, tyre, mass_rest, lower_linear, lower_quadratic,
            outputs, new_values, new_status, new_event_time_s, work):
    """The bus's co-simulation step for a batch: with ``want_outputs`` the output table (batch,
    N_OUTPUT_COLUMNS) at t_k (IMU at the passenger point, tyre loads, ...), with ``want_step`` the state at
    t_k + dt: classical RK4 in ceil(dt / max step) substeps, damper force and steer held, the road linear
    (q(t) = road + road_rate (t - t_k)), sharing the derivative at t_k with the outputs. Members already
    flagged stay frozen (not integrated); one whose |roll| passes the limit is flagged STATUS_ROLLOVER, one
    whose state stops being finite STATUS_NUMERICAL_FAILURE (its last finite state kept), with the time.

    Arrays batch-first (batch, ...) as the callers keep them; the members' work runs in :func:`_rk4_substep`
    on a structure of arrays laid over ``work`` (batch, >= N_SOA_ROWS; the caller keeps it: a fresh array
    per step cost page faults), or below LANES_MIN_BATCH member by member (:func:`_member_substeps`, the
    same operations). Every member's numbers are the same whatever the batch size, the member's
    place in it or the thread (members are independent, every lane rounds alike)."""
    batch = values.shape[0]
    substeps = max(1, math.ceil(dt / scalars[MAX_STEP] - 1e-9))
    h = dt / substeps
    soa = work.reshape(work.size)[:N_SOA_ROWS * batch].reshape((N_SOA_ROWS, batch))
    if batch < LANES_MIN_BATCH:
        for b in range(batch):
            _member_substeps(b, values, road, road_rate, damper_force, steer, speed_setpoint, substeps, h,
                             want_step, soa, _XB if substeps % 2 == 1 else _XA, corner, matrices, scalars, tyre,
                             mass_rest, lower_linear, lower_quadratic)
    else:
        _lanes(values, road, road_rate, damper_force, steer, speed_setpoint, substeps, h, want_step, soa, corner,
               matrices, scalars, tyre, mass_rest, lower_linear, lower_quadratic)
    if want_outputs:
        _fill_outputs(values, time_s, soa, outputs)
    if not want_step:
        return
    final = _XB if substeps % 2 == 1 else _XA
    for b in range(batch):
        new_status[b] = status[b]
        new_event_time_s[b] = event_time_s[b]
        finite = True
        for i in range(N_STATES):
            if not np.isfinite(soa[final + i, b]):
                finite = False
        if status[b] != STATUS_OK or not finite:  # frozen, or failed now: the last finite state kept
            if status[b] == STATUS_OK:
                new_status[b] = STATUS_NUMERICAL_FAILURE
                new_event_time_s[b] = time_s[b] + dt
            for i in range(N_STATES):
                new_values[b, i] = values[b, i]
            continue
        if np.abs(soa[final + 3, b]) > scalars[ROLL_LIMIT]:
            new_status[b] = STATUS_ROLLOVER
            new_event_time_s[b] = time_s[b] + dt
        for i in range(N_STATES):
            new_values[b, i] = soa[final + i, b]


@njit(cache=True)
def _fill_outputs(values, time_s, soa, outputs):
    """The output table (batch, N_OUTPUT_COLUMNS) from the state at t_k and the lanes' output rows."""
    for b in range(values.shape[0]):
        out = outputs[b]
        out[OUT_TIME] = time_s[b]
        for j in range(4):
            out[OUT_STROKE + j] = values[b, 6 + j]
            out[OUT_STROKE_RATE + j] = values[b, 16 + j]
        out[OUT_ROLL], out[OUT_PITCH], out[OUT_YAW] = values[b, 3], values[b, 4], values[b, 5]
        for i in range(3):
            out[OUT_OMEGA + i] = values[b, 13 + i]
        out[OUT_X], out[OUT_Y], out[OUT_FORWARD], out[OUT_LATERAL_SPEED] = (values[b, 0], values[b, 1],
                                                                            values[b, 10], values[b, 11])
        for i in range(N_OUTPUT_ROWS):
            out[OUTPUT_ROWS[i]] = soa[_OUT + i, b]


@njit(cache=True, error_model="numpy")
def evaluate(values, road, road_rate, damper_force, steer, speed_setpoint,
             corner, matrices, scalars, tyre, mass_rest, lower_linear, lower_quadratic,
             derivative, tyre_load, gravity_body, acceleration):
    """:func:`derivative_of` for every member of a batch (arrays batch-first; a diagnostic, not vectorised)."""
    for b in range(values.shape[0]):
        x = _load21_row(values[b])
        d, load, gravity, a = _member_derivative(x, (road[b, 0], road[b, 1], road[b, 2], road[b, 3]),
                                            (road_rate[b, 0], road_rate[b, 1], road_rate[b, 2], road_rate[b, 3]),
                                            (damper_force[b, 0], damper_force[b, 1], damper_force[b, 2],
                                             damper_force[b, 3]), steer[b], speed_setpoint[b], corner, matrices,
                                            scalars, tyre, mass_rest, lower_linear, lower_quadratic)
        for i in range(N_STATES):
            derivative[b, i] = d[i]
        for j in range(4):
            tyre_load[b, j] = load[j]
        for i in range(3):
            gravity_body[b, i] = gravity[i]
        for i in range(N_SPEEDS):
            acceleration[b, i] = a[i]


@njit(cache=True, forceinline=True)
def _load21_row(row):
    return (row[0], row[1], row[2], row[3], row[4], row[5], row[6], row[7], row[8], row[9], row[10], row[11],
            row[12], row[13], row[14], row[15], row[16], row[17], row[18], row[19], row[20])


@njit(cache=True)
def mass_matrix_into(stroke, mass_rest, lower_linear, lower_quadratic, matrix):
    """M(s) (10, 10) at strokes (4,): :func:`ehers_vehicle.mass_solve.mass_lower` (the step's own polynomial)
    mirrored into the full symmetric matrix."""
    lower = mass_lower(stroke[0], stroke[1], stroke[2], stroke[3], mass_rest, lower_linear, lower_quadratic)
    e = 0
    for i in range(N_SPEEDS):
        for j in range(i + 1):
            matrix[i, j] = lower[e]
            matrix[j, i] = lower[e]
            e += 1


@njit(cache=True)
def _solve_spd(matrix, rhs, out):
    """Solve M a = rhs for a symmetric positive definite 10 x 10 M (only its lower triangle is read) by
    :func:`ehers_vehicle.mass_solve.cholesky_solve`, the step's own solver."""
    lower = (matrix[0, 0], matrix[1, 0], matrix[1, 1], matrix[2, 0], matrix[2, 1], matrix[2, 2], matrix[3, 0],
             matrix[3, 1], matrix[3, 2], matrix[3, 3], matrix[4, 0], matrix[4, 1], matrix[4, 2], matrix[4, 3],
             matrix[4, 4], matrix[5, 0], matrix[5, 1], matrix[5, 2], matrix[5, 3], matrix[5, 4], matrix[5, 5],
             matrix[6, 0], matrix[6, 1], matrix[6, 2], matrix[6, 3], matrix[6, 4], matrix[6, 5], matrix[6, 6],
             matrix[7, 0], matrix[7, 1], matrix[7, 2], matrix[7, 3], matrix[7, 4], matrix[7, 5], matrix[7, 6],
             matrix[7, 7], matrix[8, 0], matrix[8, 1], matrix[8, 2], matrix[8, 3], matrix[8, 4], matrix[8, 5],
             matrix[8, 6], matrix[8, 7], matrix[8, 8], matrix[9, 0], matrix[9, 1], matrix[9, 2], matrix[9, 3],
             matrix[9, 4], matrix[9, 5], matrix[9, 6], matrix[9, 7], matrix[9, 8], matrix[9, 9])
    a = cholesky_solve(lower, (rhs[0], rhs[1], rhs[2], rhs[3], rhs[4], rhs[5], rhs[6], rhs[7], rhs[8], rhs[9]))
    for i in range(N_SPEEDS):
        out[i] = a[i]


@njit(cache=True)
def mass_matrices(stroke, mass_rest, lower_linear, lower_quadratic, out):
    """M(s) (batch, 10, 10) at strokes (batch, 4): :func:`mass_matrix_into` per member."""
    for b in range(stroke.shape[0]):
        mass_matrix_into(stroke[b], mass_rest, lower_linear, lower_quadratic, out[b])
