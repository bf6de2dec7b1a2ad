"""What float32 would cost in accuracy: the study's scores with values rounded to float32, against float64.

    .venv/bin/python bench/float32_cost.py [--quick] [--duration-s 20] [--warmup-s 2] [--seed 1]
        [--designs corners|centre] [--groups] [--noise-ulps 16] [--output bench/results/float32_cost.json]

Issue 11: "float32 only if the scores stay within 1e-6 relative of float64 over the study's design space;
otherwise say what it costs in accuracy and leave it out." No float32 kernel exists (engine, kernels, units,
road and scorer are float64), so this measures BOUNDS, not a float32 engine:

* ``float64``: the step-by-step driver of this script (the Python loop of ``ehers_cosim.engine.run_episode``:
  the same calls in the same order), unrounded. It must equal ``run_episode``'s compiled loop bit for bit
  (checked every run, recorded as ``driver_equals_run_episode``), so rounding is the only change below.
* ``state32`` (storage alone, a LOWER bound of float32's error): after every communication step the
  integrated states (the bus's 21 state values, the units' shaft speeds and currents) are rounded to float32;
  all arithmetic stays float64.
* ``exchange32``: ``state32`` plus every value exchanged between the models rounded to float32 (the road's
  elevations and segment rates, the units' damper forces, the scorer's inputs: specific force, currents, tyre
  loads): what float32 messages / buffers cost, still before any float32 arithmetic.
* ``state32_offset``: ``state32`` with x, z and u stored as deviations from the nominal run (x - (x_0 + u_0 t),
  z - z_0, u - u_0; the others as they are): what a float32 engine designed around small numbers would store.
* ``offset_noise`` (an ESTIMATE of well-conditioned float32 arithmetic, not a measurement): ``state32_offset``
  with each state component's increment over the step multiplied by (1 + e), e uniform in
  +-``--noise-ulps`` x 2^-24, seeded: the kernels' float32 rounding if it stayed a few tens of ulps of each
  increment (no cancellation).
* ``scorer64_coefficients32``: the scorer in float64 with its weighting filters' coefficients rounded to
  float32: how much of ``scorer32`` is the filters' coefficients (the filter itself changes) rather than the
  arithmetic.
* ``state32:GROUP`` (``--groups``): ``state32`` of one group of states alone: where the error comes from.
* ``scorer32`` (float32 arithmetic, of the scorer only): the float64 episode's recorded signals scored with
  the ISO 2631-1 weighting filters (``scipy.signal.sosfilt``, float32 sections and data: float32 arithmetic)
  and the r.m.s. / ENG sums in float32, per chunk of ``METRIC_CHUNK_STEPS`` as the accumulators sum; against
  the same computation in float64 (which reproduces the engine's scores, recorded).

Not measured: float32 arithmetic inside the bus and unit kernels (RK4 stages, the mass-matrix solve, tyre
forces) - it adds to the rounding of ``state32`` (each stage's result is rounded as well), so the float32
engine's error is at least ``state32``'s. Designs: the 16 corners of the optimisation box (piston diameter,
rod diameter, load resistance, motor displacement at +-30 %, ehers_optimizer.design_space) and the centre
(``--designs corners``; a corner that is no valid unit, a rod as wide as the piston, is left out and named),
all members of one batch on one road; class B, 70 km/h (the study's settings).
Per score the largest relative difference |x32 - x64| / |x64| over the designs. Writes the JSON atomically.
"""
from __future__ import annotations

import argparse
import datetime
import itertools
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy import signal

from ehers_common.atomic_output import check_output_file, write_json_atomic
from ehers_common.validation import ParameterError
from ehers_cosim.engine import road_profiles, run_episode
from ehers_interfaces.conditions import EpisodeConditions
from ehers_metrics.comfort import SEAT_WEIGHTINGS
from ehers_metrics.weighting_digital import DEFAULT_DESIGN, WeightingFilter
from ehers_metrics.episode_scorer import METRIC_CHUNK_STEPS, EpisodeScorer, EpisodeScores, scoreable_tyre_loads
from ehers_optimizer.design_space import OPTIMISATION_VARIABLES, DesignSpace
from ehers_optimizer.study_settings import StudySettings
from ehers_suspension.parameter_file import load_ehers_parameters
from ehers_suspension.parameters import EhersParameters
from ehers_suspension.unit import EhersUnits, UnitState
from ehers_vehicle.bus import N_STATES, BusModel, BusState, bus_exchange
from ehers_vehicle.parameters import load_bus_parameters

SCORES = ("a_xw", "a_yw", "a_zw", "a_v", "eng_w", "mean_power_w", "ltr_peak")
VARIANTS = ("state32", "exchange32", "state32_offset", "offset_noise")
#: state32 of one group of states only (where the error comes from): the bus's state columns (STATE_NAMES) or
#: the units' states
GROUPS: dict[str, tuple[int, ...]] = {
    "position_x": (0,), "position_y": (1,), "position_z": (2,), "angles": (3, 4, 5), "strokes": (6, 7, 8, 9), "velocity_uvw": (10, 11, 12),
    "angular_velocity_pqr": (13, 14, 15), "stroke_rates": (16, 17, 18, 19), "speed_error_integral": (20,),
    "units": (),
}
TOLERANCE = 1e-6


def f32(values: np.ndarray) -> np.ndarray:
    """``values`` rounded to the nearest float32 (round to nearest even), held as float64."""
    return np.asarray(values, dtype=np.float64).astype(np.float32).astype(np.float64)


def design_rows(which: str) -> tuple[list[dict[str, float]], list[str], list[str]]:
    """The designs (EhersParameters fields), their labels, and the labels of the corners left out: the box's 16
    corners (signs in OPTIMISATION_VARIABLES order) and centre, or the centre. A corner that is no valid unit
    (EhersParameters refuses it, e.g. a rod as wide as the piston) is left out."""
    initial = load_ehers_parameters()
    space = DesignSpace.around(initial, OPTIMISATION_VARIABLES, StudySettings().spread)
    rows = [dict(zip(space.names, space.initial_point))]
    labels, invalid = ["centre"], []
    if which == "corners":
        for signs in itertools.product((0, 1), repeat=space.dimension):
            point = dict(zip(space.names, np.where(np.array(signs) == 1, space.upper, space.lower)))
            label = "".join("+" if s else "-" for s in signs)
            try:
                initial.replace(**point)
            except ParameterError:
                invalid.append(label)
                continue
            rows.append(point)
            labels.append(label)
    return rows, labels, invalid


def drive(conditions: EpisodeConditions, ehers: EhersParameters, bus, batch: int, rounding: str = "none",
          record: bool = False, noise_ulps: float = 0.0, seed: int = 0):
    """One episode step by step, as run_episode's Python loop (engine.py), with ``rounding``:
    "none", "state32", "exchange32", "state32_offset", "offset_noise" (module docstring) or "state32:GROUP" (only
    the states of GROUPS[GROUP]). ``noise_ulps``, ``seed``: offset_noise's increment noise.
    Returns (EpisodeScores, status, signals or None)."""
    group = rounding.partition(":")[2]
    state_rounded = rounding in ("state32", "exchange32", "state32_offset", "offset_noise") or bool(group)
    offset = rounding in ("state32_offset", "offset_noise")
    noise = rounding == "offset_noise"
    rng = np.random.default_rng(seed)
    exchange_rounded = rounding == "exchange32"
    columns = np.zeros(N_STATES, dtype=bool)
    columns[list(GROUPS[group]) if group else slice(None)] = True
    round_units = group in ("", "units")
    roads, rates = road_profiles(conditions, bus, [conditions.seed])
    if exchange_rounded:
        roads, rates = f32(roads), f32(rates)
    bus_model = BusModel(bus, batch=batch)
    units = EhersUnits(ehers, shape=(batch, 4))
    bus_state = bus_model.initial_state(conditions.speed_mps)
    start = bus_state.values.copy()  # state32_offset: x - (x_0 + u_0 t), z - z_0, u - u_0 are stored
    unit_state = units.initial_state()
    resistance = np.broadcast_to(np.asarray(ehers.load_resistance, dtype=float).reshape(-1, 1), (batch, 4))
    scorer = EpisodeScorer(conditions, bus.gravity_mps2, batch)
    steer = np.zeros(batch)
    dt = conditions.step_s
    total = conditions.total_steps
    signals = {"force": np.empty((total, batch, 3)), "current": np.empty((total, batch, 4)),
               "tyre_load": np.empty((total, batch, 4))} if record else None
    for k in range(total):
        road_now = np.broadcast_to(roads[k], (batch, 4))
        rate_now = np.broadcast_to(rates[k], (batch, 4))
        unit_state, unit_out = units.step(unit_state, bus_state.stroke, bus_state.stroke_rate, dt)
        force = f32(unit_out.damper_force) if exchange_rounded else unit_out.damper_force
        before = bus_state.values
        outputs, bus_state = bus_exchange(bus_model, bus_state, road_now, rate_now, force, steer, dt)
        if noise:  # each component's increment off by up to noise_ulps float32 units in the last place
            relative_error = noise_ulps * 2.0 ** -24 * rng.uniform(-1.0, 1.0, size=before.shape)
            bus_state = BusState(bus_state.values + (bus_state.values - before) * relative_error, bus_state.time_s,
                                 bus_state.speed_setpoint_mps, bus_state.status, bus_state.event_time_s)
        specific, current, tyre = outputs.imu_specific_force, unit_out.current, outputs.tyre_load
        if exchange_rounded:
            specific, current, tyre = f32(specific), f32(current), f32(tyre)
        if record:
            signals["force"][k], signals["current"][k], signals["tyre_load"][k] = specific, current, tyre
        scorer.add_step(specific, current, resistance, scoreable_tyre_loads(tyre, bus_state.status))
        if state_rounded:
            ok = bus_state.status == 0
            if offset:
                nominal = start.copy()
                nominal[:, 0] += start[:, 10] * (k + 1) * dt
                rounded = nominal + f32(bus_state.values - nominal)
            else:
                rounded = f32(bus_state.values)
            values = np.where(ok[:, None] & columns[None, :], rounded, bus_state.values)
            bus_state = BusState(values, bus_state.time_s, bus_state.speed_setpoint_mps, bus_state.status,
                                 bus_state.event_time_s)
            if round_units:
                unit_state = UnitState(shaft_speed=f32(unit_state.shaft_speed), current=f32(unit_state.current))
    return scorer.result(), bus_state.status.copy(), signals


def scorer_in(dtype, signals: dict[str, np.ndarray], conditions: EpisodeConditions, resistance: np.ndarray,
              gravity: float, coefficients_f32: bool = False) -> dict[str, np.ndarray]:
    """a_xw, a_yw, a_zw, a_v, ENG, mean power of recorded signals with every operation in ``dtype``: the ISO
    2631-1 weighting sections of ComfortAccumulator run with sosfilt from t = 0 (its start: the steady state
    of the first sample), sums per chunk of METRIC_CHUNK_STEPS added to running sums (the accumulators' way),
    over the scored window (docs/model.md section 3). ``coefficients_f32``: the weighting sections rounded to
    float32 (whatever ``dtype``): the part of scorer32's error that is the filters' coefficients alone."""
    fs = 1.0 / conditions.step_s
    warmup, total = conditions.warmup_steps, conditions.total_steps
    filters = [WeightingFilter(name, fs, (), DEFAULT_DESIGN) for name in SEAT_WEIGHTINGS]  # ComfortAccumulator's
    acceleration = signals["force"].astype(dtype).copy()  # (steps, batch, 3)
    acceleration[:, :, 2] -= dtype(gravity)
    sums = np.zeros((acceleration.shape[1], 3), dtype=dtype)
    for axis, filt in enumerate(filters):
        sos = (f32(filt.sos) if coefficients_f32 else filt.sos).astype(dtype)
        x = np.ascontiguousarray(acceleration[:, :, axis].T)  # (batch, steps)
        zi = (signal.sosfilt_zi(filt.sos)[:, None, :] * acceleration[0, :, axis].astype(np.float64)[None, :, None])
        weighted, _ = signal.sosfilt(sos, x, axis=-1, zi=zi.astype(dtype))
        if weighted.dtype != dtype:
            raise RuntimeError(f"sosfilt computed in {weighted.dtype}, not {np.dtype(dtype)}")
        for start in range(warmup, total, METRIC_CHUNK_STEPS):
            chunk = weighted[:, start:min(start + METRIC_CHUNK_STEPS, total)]
            sums[:, axis] += (chunk * chunk).sum(axis=-1, dtype=dtype)
    n = dtype(total - warmup)
    rms = np.sqrt(sums / n)
    k = np.asarray(conditions.comfort_k, dtype=dtype)
    a_v = np.sqrt(((k * rms) ** 2).sum(axis=-1, dtype=dtype))
    current = signals["current"].astype(dtype)
    power = (resistance.astype(dtype)[None, :, None] * current * current).sum(axis=-1, dtype=dtype)  # (steps, batch)
    quarter_sq = np.zeros(current.shape[1], dtype=dtype)
    power_sum = np.zeros(current.shape[1], dtype=dtype)
    for start in range(warmup, total, METRIC_CHUNK_STEPS):
        chunk = power[start:min(start + METRIC_CHUNK_STEPS, total)]
        quarter = chunk / dtype(4)
        quarter_sq += (quarter * quarter).sum(axis=0, dtype=dtype)
        power_sum += chunk.sum(axis=0, dtype=dtype)
    return {"a_xw": rms[:, 0], "a_yw": rms[:, 1], "a_zw": rms[:, 2], "a_v": a_v,
            "eng_w": np.sqrt(quarter_sq / n), "mean_power_w": power_sum / n}


def relative(reference: dict[str, np.ndarray], other: dict[str, np.ndarray]) -> dict[str, dict]:
    """Per score: the largest |other - reference| / |reference| over the designs, and its design index."""
    out = {}
    for name in reference:
        ref = np.asarray(reference[name], dtype=np.float64)
        diff = np.abs(np.asarray(other[name], dtype=np.float64) - ref) / np.abs(ref)
        worst = int(np.argmax(diff))
        out[name] = {"max_relative": float(diff[worst]), "median_relative": float(np.median(diff)),
                     "worst_design": worst, "within_1e-6": bool(diff.max() <= TOLERANCE)}
    return out


def as_dict(scores: EpisodeScores) -> dict[str, np.ndarray]:
    return {name: np.asarray(getattr(scores, name), dtype=np.float64) for name in SCORES}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a 1 s scored window after 2 s warm-up, centre + 2 corners")
    parser.add_argument("--duration-s", type=float, default=20.0, help="scored window, s (the study's search: 20)")
    parser.add_argument("--warmup-s", type=float, default=2.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--designs", choices=("corners", "centre"), default="corners")
    parser.add_argument("--noise-ulps", type=float, default=16.0,
                        help="offset_noise: each step's state increment off by up to this many float32 ulps")
    parser.add_argument("--groups", action="store_true",
                        help="also state32 of each group of states alone (GROUPS: where the error comes from)")
    parser.add_argument("--output", default=str(Path(__file__).parent / "results" / "float32_cost.json"))
    args = parser.parse_args(argv)
    check_output_file("--output", args.output)
    settings = StudySettings()
    duration, warmup = (1.0, 2.0) if args.quick else (args.duration_s, args.warmup_s)
    conditions = EpisodeConditions(speed_mps=settings.speed_kmh / 3.6, road_class=settings.road_class,
                                   duration_s=duration, warmup_s=warmup, step_s=settings.step_s, seed=args.seed)
    rows, labels, invalid = design_rows(args.designs)
    if args.quick:
        rows, labels = rows[:1] + rows[1:2] + rows[-1:], labels[:1] + labels[1:2] + labels[-1:]
    initial = load_ehers_parameters()
    ehers = EhersParameters.stack([initial.replace(**row) for row in rows])
    bus = load_bus_parameters()
    batch = len(rows)
    load_before = os.getloadavg()
    started = time.perf_counter()

    compiled = run_episode(conditions, ehers, bus)
    reference, status, signals = drive(conditions, ehers, bus, batch, "none", record=True)
    if not (np.all(status == 0) and np.all(compiled.status == 0)):
        raise RuntimeError(f"a member's bus model failed (status {status.tolist()}): no valid scores to compare")
    equal = {name: bool(np.array_equal(getattr(compiled.scores, name), getattr(reference, name))) for name in SCORES}
    reference_scores = as_dict(reference)
    results = {}
    for variant in VARIANTS + (tuple(f"state32:{group}" for group in GROUPS) if args.groups else ()):
        scores, status, _ = drive(conditions, ehers, bus, batch, variant, noise_ulps=args.noise_ulps, seed=args.seed)
        if not np.all(status == 0):
            raise RuntimeError(f"{variant}: a member's bus model failed (status {status.tolist()})")
        results[variant] = relative(reference_scores, as_dict(scores))
        print(variant, {name: f"{value['max_relative']:.2e}" for name, value in results[variant].items()}, flush=True)
    resistance = np.asarray(ehers.load_resistance, dtype=np.float64).reshape(-1)
    scorer64 = scorer_in(np.float64, signals, conditions, resistance, bus.gravity_mps2)
    scorer32 = scorer_in(np.float32, signals, conditions, resistance, bus.gravity_mps2)
    scorer64_vs_engine = {name: float(np.max(np.abs(scorer64[name] - reference_scores[name])
                                              / np.abs(reference_scores[name]))) for name in scorer64}
    results["scorer32"] = relative(scorer64, scorer32)
    results["scorer64_coefficients32"] = relative(scorer64, scorer_in(np.float64, signals, conditions, resistance,
                                                                      bus.gravity_mps2, coefficients_f32=True))
    print("scorer64_coefficients32", {name: f"{value['max_relative']:.2e}"
                                      for name, value in results["scorer64_coefficients32"].items()})
    print("scorer32", {name: f"{value['max_relative']:.2e}" for name, value in results["scorer32"].items()})
    wall = time.perf_counter() - started
    try:
        commit = subprocess.run(["git", "-C", str(Path(__file__).parent), "rev-parse", "HEAD"], capture_output=True,
                                text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    document = {
        "what": "relative difference of the study's scores against float64 when values are rounded to float32 "
                "(bench/float32_cost.py docstring: state32 and exchange32 are lower bounds of a float32 engine's "
                "error; scorer32 is float32 arithmetic of the scorer alone)",
        "command": "bench/float32_cost.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "commit": commit, "python": platform.python_version(), "numpy": np.__version__,
        "load_before": list(load_before), "load_after": list(os.getloadavg()), "wall_time_s": wall,
        "conditions": {"road_class": conditions.road_class, "speed_mps": conditions.speed_mps,
                       "duration_s": conditions.duration_s, "warmup_s": conditions.warmup_s,
                       "step_s": conditions.step_s, "seed": conditions.seed},
        "design_variables": list(OPTIMISATION_VARIABLES),
        "designs": [{"label": label, **row} for label, row in zip(labels, rows)],
        "corners_left_out_invalid": invalid,
        "tolerance_relative": TOLERANCE, "noise_ulps": args.noise_ulps,
        "driver_equals_run_episode": equal,
        "scorer64_vs_engine_max_relative": scorer64_vs_engine,
        "float64_scores": {name: values.tolist() for name, values in reference_scores.items()},
        "variants": results,
        "within_tolerance": {variant: all(value["within_1e-6"] for value in result.values())
                             for variant, result in results.items()},
    }
    write_json_atomic(args.output, document)
    print(f"driver == run_episode: {equal}; scorer64 vs engine {scorer64_vs_engine}; wall {wall:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
