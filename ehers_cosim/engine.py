"""The in-process co-simulation engine: road -> bus -> four EHERS units -> metrics, at a fixed step.

It follows exactly the communication scheme of ARCHITECTURE.md (the one the ROS graph uses), so a graph
episode can be checked against it number for number. Per communication step k (t_k = k dt):

1. road: elevation q_k of each wheel and the segment rate (q_{k+1} - q_k) / dt;
2. bus: stroke_k and stroke_rate_k from its state at t_k;
3. units: damper force, currents, ... over [t_k, t_k+1] from (stroke_k, stroke_rate_k), state advanced;
4. bus: IMU and tyre loads at t_k (with the step's damper force), then integration to t_{k+1};
5. metrics: running ISO 2631-1 filters and sums over the window after ``warmup_s`` (no histories kept
   unless ``record=True``: then :class:`EpisodeHistories`, preallocated, 264 bytes per member-step).

A member whose bus model failed (``BusState.status`` not ``STATUS_OK``: rollover, numerical failure; its
state is frozen from then on) has no valid scores: :func:`run_episode` gives it NaN scores and
``EpisodeResult.ok`` False, the same rule as the graph (whose ``bus_dynamics`` ends such an episode with an
ERROR result). Clients check ``ok`` / ``status``; a NaN can never pass for a score in a table.

Every member of a batch is one EHERS parameter set (and optionally its own road seed); the bus is the
same for all. The road is read in windows (``ehers_road.episode_road.EpisodeRoad``) and metrics are computed in chunks, so
memory does not grow with the episode's length.

Two loops run the same steps with the same calls: the compiled one (:func:`_run_steps`, the default) does
steps 1-4, the scorer's buffering and, with ``record=True``, the histories' rows for a whole chunk of steps
in one numba call, calling the very kernels ``EhersUnits.step`` and ``BusModel.advance`` call
(``ehers_suspension.kernels.unit_step``, ``ehers_vehicle.kernels.advance``), so the numbers (scores and
histories) are bit for bit those of the Python loop (tests); the Python loop (``compiled=False``, the
reference) calls the objects step by step like the graph's nodes do. From THREAD_MIN_BATCH members the
compiled loop's two threads also hand a complete chunk over to the scorer, each its own members
(``EpisodeScorer.drain_members``: the accumulators' compiled kernels, ``ehers_metrics.score_kernels``, the
code the graph's metrics node runs).
"""
from __future__ import annotations

import dataclasses
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from numba import njit

from ehers_common.kernel_cache import announce_cold_compile
from ehers_common.validation import ParameterError
from ehers_interfaces.conditions import EpisodeConditions
from ehers_metrics.episode_scorer import METRIC_CHUNK_STEPS, EpisodeScorer, EpisodeScores, scoreable_tyre_loads
from ehers_road.episode_road import EpisodeRoad, episode_road
from ehers_suspension.parameters import EhersParameters
from ehers_suspension.kernels import INPUTS_OK, OUTPUT_NAMES, unit_step
from ehers_suspension.unit import EhersUnits, UnitState
from ehers_vehicle import kernels as bus_kernels
from ehers_vehicle.bus import BusModel, BusState, bus_exchange
from ehers_vehicle.parameters import BusParameters, load_bus_parameters

@dataclass
class EpisodeResult:
    """Scores of every batch member (arrays of shape (batch,)), SI units, plus run facts.

    ``status``: the bus model's per member (``ehers_vehicle.bus.STATUS_*``); the scores of a member not ok
    are NaN. ``parameters``: for a graph episode, the complete parameter sets its nodes ran with (the
    ``parameters`` section of ehers_cosim.parameter_record); empty for the in-process engine, whose
    caller holds them.
    """

    scores: EpisodeScores
    status: np.ndarray
    wall_time_s: float
    histories: dict[str, np.ndarray] = field(default_factory=dict)
    parameters: dict[str, object] = field(default_factory=dict)

    def __getattr__(self, name: str):  # a_xw, a_v, eng_w, ... straight from the scores
        if name in ("scores", "__setstate__"):
            raise AttributeError(name)
        return getattr(self.scores, name)

    def member(self, index: int) -> dict[str, float]:
        """One member's scores as plain floats (the JSON the CLI writes)."""
        return self.scores.member(index)

    @property
    def ok(self) -> np.ndarray:
        """(batch,) bool: the bus model finished the member normally (its scores are valid)."""
        return np.asarray(self.status) == 0


def without_failed_members(scores: EpisodeScores, status: np.ndarray) -> EpisodeScores:
    """``scores`` with NaN for every member whose bus status is not ok (the rule of the module docstring)."""
    failed = np.asarray(status) != 0
    if not failed.any():
        return scores
    return dataclasses.replace(scores, **{item.name: np.where(failed, np.nan, getattr(scores, item.name))
                                          for item in dataclasses.fields(scores)})


def road_profiles(conditions: EpisodeConditions, bus: BusParameters, seeds: Sequence[int]):
    """Elevations (total_steps + 1, len(seeds), 4) and segment rates (total_steps, len(seeds), 4): the whole
    episode at once (run_episode reads the same numbers window by window)."""
    roads = [episode_road(conditions, bus.wheelbase_m, bus.track_front_m, seed) for seed in seeds]
    return np.stack([q for q, _ in roads], axis=1), np.stack([rate for _, rate in roads], axis=1)


def run_episode(
    conditions: EpisodeConditions,
    ehers: EhersParameters,
    bus: BusParameters | None = None,
    seeds: Sequence[int] | None = None,
    record: bool = False,
    progress: Callable[[int, int], None] | None = None,
    compiled: bool = True,
    record_members: Sequence[int] | None = None,
) -> EpisodeResult:
    """Run one ride episode for a batch of EHERS parameter sets (the batch of ``ehers``' array fields).

    ``seeds`` gives each member its own road (default: every member on the road of ``conditions.seed``).
    With ``record=True`` the scored window's histories (IMU, currents, power, strokes, forces; the arrays
    of :class:`EpisodeHistories`) are kept, of every member or of the members ``record_members`` lists
    (in that order: axis 1 of the arrays). ``compiled=False`` runs the step-by-step Python loop instead of
    the compiled one (same numbers, histories included; the module docstring).
    """
    started = time.perf_counter()
    bus = bus if bus is not None else load_bus_parameters()
    batch = _batch_size(ehers, seeds)
    road = _RoadWindows(conditions, bus, [conditions.seed] if seeds is None else list(seeds))

    bus_model = BusModel(bus, batch=batch)
    units = EhersUnits(ehers, shape=(batch, 4))
    bus_state = bus_model.initial_state(conditions.speed_mps)
    unit_state = units.initial_state()
    resistance = np.broadcast_to(np.asarray(ehers.load_resistance, dtype=float).reshape(-1, 1), (batch, 4))
    scorer = EpisodeScorer(conditions, bus.gravity_mps2, batch)
    steer = np.zeros(batch)
    dt = conditions.step_s
    total, warmup = conditions.total_steps, conditions.warmup_steps
    if record_members is not None and not record:
        raise ParameterError(f"record_members = {list(record_members)!r} needs record=True")
    history = EpisodeHistories(conditions.scored_steps, batch, record_members) if record else None
    k = 0
    while k < total:
        # the road of the METRIC_CHUNK_STEPS-aligned window holding step k (no step of either loop crosses one)
        roads, rates, base = road.window_of(k)
        if compiled:
            n = min(scorer.room(), METRIC_CHUNK_STEPS - k % METRIC_CHUNK_STEPS)
            # (the scorer's room ends at the warm-up's last step: a call is all warm-up or all scored)
            row = k - warmup if history is not None and k >= warmup else -1
            done, bus_state, unit_state = _compiled_steps(k - base, n, roads, rates, bus_model, bus_state, units,
                                                          unit_state, resistance, steer, dt, scorer, history, row)
            k += done
            if done == n:
                if progress is not None and k % METRIC_CHUNK_STEPS == 0:
                    progress(k, total)
                continue
        # one step of the Python loop: the reference path, and where the compiled loop stopped at a bad input
        # (the objects' own checks then raise the ParameterError naming it)
        road_now = np.broadcast_to(roads[k - base], (batch, 4))
        rate_now = np.broadcast_to(rates[k - base], (batch, 4))
        unit_state, unit_out = units.step(unit_state, bus_state.stroke, bus_state.stroke_rate, dt)
        outputs, bus_state = bus_exchange(bus_model, bus_state, road_now, rate_now, unit_out.damper_force, steer, dt)
        scorer.add_step(outputs.imu_specific_force, unit_out.current, resistance,
                        scoreable_tyre_loads(outputs.tyre_load, bus_state.status))
        if history is not None and k >= warmup:
            history.put(k - warmup, k * dt, outputs, unit_out)
        k += 1
        if progress is not None and k % METRIC_CHUNK_STEPS == 0:
            progress(k, total)
    return episode_result(scorer, bus_state, started, history)


def episode_result(scorer: EpisodeScorer, bus_state: BusState, started: float,
                   history: "EpisodeHistories | None") -> EpisodeResult:
    """The EpisodeResult of a finished episode (a failed member's scores NaN), timed from ``started``
    (``time.perf_counter()``)."""
    return EpisodeResult(
        scores=without_failed_members(scorer.result(), bus_state.status),
        status=bus_state.status.copy(),
        wall_time_s=time.perf_counter() - started,
        histories=history.arrays() if history is not None else {},
    )


class _RoadWindows:
    """The batch's roads streamed in METRIC_CHUNK_STEPS-aligned windows: elevations (n + 1, roads, 4) and
    rates (n, roads, 4) of the window holding a step, read in order.

    One :class:`EpisodeRoad` per distinct seed, not per member: a study's members share the road of one
    seed (common random numbers), and generating it once per member cost more than the episode (batch 500,
    4 s: 7.1 s against 2.4 s). All members on one seed give one road (axis 1 of size 1, broadcast over the
    batch as for ``seeds=None``); otherwise each member's row is taken from its seed's road. The same numbers
    either way: a road depends only on its seed (tests/test_engine_shared_roads.py)."""

    def __init__(self, conditions: EpisodeConditions, bus: BusParameters, seeds: Sequence[int]) -> None:
        distinct = list(dict.fromkeys(seeds))
        self._roads = [EpisodeRoad(conditions, bus.wheelbase_m, bus.track_front_m, seed) for seed in distinct]
        row_of = {seed: row for row, seed in enumerate(distinct)}
        members = np.array([row_of[seed] for seed in seeds], dtype=np.intp)
        #: each member's road row, None when the roads are already the members' (one road, or one per member)
        self._members = None if len(distinct) in (1, len(seeds)) else members
        self._base = -1
        self._window: tuple[np.ndarray, np.ndarray] | None = None

    def window_of(self, k: int) -> tuple[np.ndarray, np.ndarray, int]:
        """(elevations, rates, index of the window's first step) of the window holding step ``k``."""
        base = k - k % METRIC_CHUNK_STEPS
        if base != self._base:
            if base != self._roads[0].next_step:
                raise RuntimeError(f"road window of step {k} asked out of order (next is {self._roads[0].next_step})")
            windows = [road.next_window(METRIC_CHUNK_STEPS) for road in self._roads]
            elevations, rates = np.stack([q for q, _ in windows], axis=1), np.stack([r for _, r in windows], axis=1)
            if self._members is not None:
                elevations, rates = elevations[:, self._members], rates[:, self._members]
            self._window = (elevations, rates)
            self._base = base
        return (*self._window, base)


#: From this batch size on the compiled loop splits the members over two threads, each running
#: :func:`_run_steps` (nogil) on its half for the whole chunk of steps: members are independent, so the
#: numbers do not depend on the split (tests), and there is no synchronisation inside a chunk.
THREAD_MIN_BATCH = 64
_POOL: list[ThreadPoolExecutor] = []
_POOL_LOCK = threading.Lock()


def _member_ranges(batch: int) -> list[tuple[int, int]]:
    """The members' split over the threads: one range below THREAD_MIN_BATCH or on one core, else two."""
    if batch < THREAD_MIN_BATCH or (os.cpu_count() or 1) < 2:
        return [(0, batch)]
    half = (batch // 2 + 3) // 4 * 4  # (a multiple of the vector width: fewer remainder iterations)
    return [(0, half), (half, batch)]


def _pool() -> ThreadPoolExecutor:
    """One worker thread, started once, runs the second range (the calling thread runs the first)."""
    with _POOL_LOCK:
        if not _POOL:
            _POOL.append(ThreadPoolExecutor(max_workers=1, thread_name_prefix="ehers-engine"))
        return _POOL[0]


def _compiled_steps(first: int, n: int, roads, rates, bus_model: BusModel, bus_state: BusState, units: EhersUnits,
                    unit_state: UnitState, resistance, steer, dt: float, scorer: EpisodeScorer,
                    history: "EpisodeHistories | None" = None, row: int = -1, setpoints: np.ndarray | None = None):
    """Steps first .. first + n - 1 (rows of the road window ``roads``, ``rates``) in one call of
    :func:`_run_steps` per member range (:func:`_member_ranges`; two threads), n at most the scorer's room,
    their outputs written to rows row .. row + n - 1 of ``history`` when ``row >= 0``. ``setpoints`` (rows of
    the window, m/s): the speed setpoint of each step for every member (a drive, ehers_cosim.drive); None:
    the bus state's own, held.
    Returns (steps done, bus state, unit state); fewer steps than n when an input failed a check."""
    batch = bus_model.batch
    setpoint = bus_state.speed_setpoint_mps.copy()
    table = _NO_SETPOINTS if setpoints is None else np.ascontiguousarray(setpoints, dtype=float)
    values, time_s = bus_state.values.copy(), bus_state.time_s.copy()
    status, event_time_s = bus_state.status.copy(), bus_state.event_time_s.copy()
    speed = np.ascontiguousarray(unit_state.shaft_speed, dtype=float).reshape(-1).copy()
    current = np.ascontiguousarray(unit_state.current, dtype=float).reshape(-1).copy()
    acceleration, current_buffer, resistance_buffer, tyre_load_buffer, offset = scorer.buffers()
    if history is None or row < 0:
        history, row = _no_history(batch), -1
    flat_resistance = np.ascontiguousarray(resistance).reshape(-1)

    def run(lo: int, hi: int, steps: int) -> int:
        return _run_steps(first, steps, lo, hi, roads, rates, values, time_s, status, event_time_s, steer,
                          setpoint, table, dt, bus_model._tables, units._coefficients, flat_resistance,
                          speed, current, units.substeps, scorer.gravity_mps2, acceleration, current_buffer,
                          tyre_load_buffer, offset, row, scorer.warmup_steps, history.slot, *history.kernel_arrays())

    announce_cold_compile(_run_steps)
    ranges = _member_ranges(batch)
    if len(ranges) == 1:
        done = run(0, batch, n)
    else:
        state = (values, time_s, status, event_time_s, speed, current, setpoint)
        saved = tuple(array.copy() for array in state)
        second = _pool().submit(run, *ranges[1], n)
        done_first = run(*ranges[0], n)
        done_second = second.result()
        done = min(done_first, done_second)
        if done_first != done_second:  # a bad input stopped one half earlier: redo both halves up to there
            for array, copy in zip(state, saved):
                array[...] = copy
            done = run(0, batch, done)
    if done:
        def finish(lo: int, hi: int) -> None:
            """The scorer's buffers of members lo .. hi - 1 completed (resistances, failed members' tyre
            loads) and, when the chunk is complete, handed over (EpisodeScorer.drain_members: compiled, no GIL)."""
            resistance_buffer[lo:hi, offset:offset + done] = resistance[lo:hi, None, :]
            loads = tyre_load_buffer[lo:hi, offset:offset + done]
            scoreable = scoreable_tyre_loads(loads, status[lo:hi], axis_steps=True)
            if scoreable is not loads:
                loads[...] = scoreable
            if hand_over:
                scorer.drain_members(lo, hi, done)

        # the hand-over of a complete chunk runs in the two threads too, each on its own members (after the
        # steps of both: a half stopped early redoes both halves above)
        hand_over = len(ranges) > 1 and scorer.hand_over_due(done)
        if hand_over:
            second = _pool().submit(finish, *ranges[1])
            try:
                finish(*ranges[0])
            finally:
                error = second.exception()  # (waits: no thread still on this batch's arrays after a raise)
            if error is not None:
                raise error
        else:
            finish(0, batch)
        scorer.steps_added(done)
        bus_state = BusState(values, time_s, setpoint, status, event_time_s)
        unit_state = UnitState(shaft_speed=speed.reshape(batch, 4), current=current.reshape(batch, 4))
    return done, bus_state, unit_state


_NO_SETPOINTS = np.empty(0)


N_UNIT_OUTPUTS = len(OUTPUT_NAMES)
#: rows of unit_step's output table that the histories keep
_U_FORCE, _U_CURRENT, _U_VOLTAGE, _U_POWER_LOAD = (OUTPUT_NAMES.index(name) for name in
                                                   ("damper_force", "current", "voltage", "power_load"))


@njit(cache=True, error_model="numpy", nogil=True)
def _run_steps(first, n, lo, hi, roads, rates, all_values, all_time_s, all_status, all_event_time_s, all_steer,
               all_speed_setpoint, setpoints, dt, tables, all_unit_coefficients, all_resistance, all_shaft_speed,
               all_current, substeps, gravity, acceleration, current_buffer, tyre_load_buffer, offset, row,
               warmup_steps, all_slot, h_time, h_force, h_stroke, h_stroke_rate, h_tyre_load, h_roll, h_pitch,
               h_damper_force, h_current, h_voltage, h_power_load, h_forward_speed, h_distance):
    """Steps 1-4 of the scheme and the scorer's buffering (EpisodeScorer.add_step's operations) for steps
    first .. first + n - 1, state arrays updated in place: the same kernels, in the same order, as the
    Python loop. With ``row >= 0`` also the histories' rows row .. row + n - 1 (EpisodeHistories.put's
    values; member b in column slot[b], none where it is -1): row r is step r + warmup_steps; the forward
    speed and distance only when their arrays have rows (a drive's histories).
    ``setpoints`` (rows like ``roads``'): when not empty, step k's speed setpoint of every member, written
    into ``speed_setpoint`` (a drive); empty: ``speed_setpoint`` held.
    Stops before a step whose inputs fail the checks of EhersUnits.step / BusModel.advance (non-finite);
    returns the number of steps done.
    Only members lo .. hi - 1 (of the ``all_*`` arrays, updated in place; the buffers' and histories' member
    axes are the whole batch's): a thread runs one range without the GIL while another runs another."""
    corner, matrices, scalars, tyre, mass_rest, lower_linear, lower_quadratic = tables
    values, time_s = all_values[lo:hi].copy(), all_time_s[lo:hi].copy()
    status, event_time_s = all_status[lo:hi].copy(), all_event_time_s[lo:hi].copy()
    steer, speed_setpoint, slot = all_steer[lo:hi].copy(), all_speed_setpoint[lo:hi].copy(), all_slot[lo:hi]
    unit_coefficients = all_unit_coefficients[:, 4 * lo:4 * hi].copy()
    resistance = all_resistance[4 * lo:4 * hi].copy()
    shaft_speed, current = all_shaft_speed[4 * lo:4 * hi].copy(), all_current[4 * lo:4 * hi].copy()
    done = _steps_of_range(first, n, lo, roads, rates, values, time_s, status, event_time_s, steer, speed_setpoint,
                           setpoints, dt, corner, matrices, scalars, tyre, mass_rest, lower_linear,
                           lower_quadratic, unit_coefficients, resistance, shaft_speed, current, substeps, gravity,
                           acceleration, current_buffer, tyre_load_buffer, offset, row, warmup_steps, slot, h_time, h_force,
                           h_stroke, h_stroke_rate, h_tyre_load, h_roll, h_pitch, h_damper_force, h_current,
                           h_voltage, h_power_load, h_forward_speed, h_distance)
    all_values[lo:hi] = values
    all_speed_setpoint[lo:hi] = speed_setpoint
    all_time_s[lo:hi], all_status[lo:hi], all_event_time_s[lo:hi] = time_s, status, event_time_s
    all_shaft_speed[4 * lo:4 * hi], all_current[4 * lo:4 * hi] = shaft_speed, current
    return done


@njit(cache=True, error_model="numpy", nogil=True)
def _steps_of_range(first, n, lo, roads, rates, values, time_s, status, event_time_s, steer, speed_setpoint,
                    setpoints, dt, corner, matrices, scalars, tyre, mass_rest, lower_linear, lower_quadratic,
                    unit_coefficients, resistance, shaft_speed, current, substeps, gravity, acceleration,
                    current_buffer, tyre_load_buffer, offset, row, warmup_steps, slot, h_time, h_force, h_stroke,
                    h_stroke_rate, h_tyre_load, h_roll, h_pitch, h_damper_force, h_current, h_voltage, h_power_load,
                    h_forward_speed, h_distance):
    """:func:`_run_steps`' loop on the range's own arrays (member b is member lo + b of the buffers)."""
    batch = values.shape[0]
    shared_road = roads.shape[1] == 1
    road = np.empty((batch, 4))
    rate = np.empty((batch, 4))
    stroke = np.empty(batch * 4)
    stroke_rate = np.empty(batch * 4)
    new_speed = np.empty(batch * 4)
    new_current = np.empty(batch * 4)
    unit_out = np.empty((N_UNIT_OUTPUTS, batch * 4))
    table = np.empty((batch, bus_kernels.N_OUTPUT_COLUMNS))
    new_values = np.empty_like(values)
    new_status = np.empty_like(status)
    new_event_time_s = np.empty_like(event_time_s)
    work = np.empty((batch, bus_kernels.N_WORK))
    varying = setpoints.shape[0] > 0
    motion = h_forward_speed.shape[0] > 0
    for step in range(n):
        k = first + step
        if varying:
            for b in range(batch):
                speed_setpoint[b] = setpoints[k]
        for b in range(batch):
            source = 0 if shared_road else lo + b
            for j in range(4):
                road[b, j] = roads[k, source, j]
                rate[b, j] = rates[k, source, j]
                stroke[4 * b + j] = values[b, 6 + j]
                stroke_rate[4 * b + j] = values[b, 16 + j]
        if unit_step(unit_coefficients, stroke, stroke_rate, resistance, shaft_speed, current, dt, substeps,
                     new_speed, new_current, unit_out) != INPUTS_OK:
            return step
        force = unit_out[0].reshape((batch, 4))
        for i in range(batch * 4):
            if not np.isfinite(unit_out[0, i]):
                return step
        bus_kernels.advance(values, time_s, status, event_time_s, road, rate, force, steer, speed_setpoint, dt,
                            True, True, corner, matrices, scalars, tyre, mass_rest, lower_linear, lower_quadratic,
                            table, new_values, new_status, new_event_time_s, work)
        column = offset + step
        if row >= 0:
            r = row + step
            h_time[r] = (r + warmup_steps) * dt  # k dt, as the Python loop's
            for b in range(batch):
                s = slot[b]
                if s < 0:
                    continue
                for c in range(3):
                    h_force[r, s, c] = table[b, bus_kernels.OUT_SPECIFIC_FORCE + c]
                for j in range(4):
                    h_stroke[r, s, j] = table[b, bus_kernels.OUT_STROKE + j]
                    h_stroke_rate[r, s, j] = table[b, bus_kernels.OUT_STROKE_RATE + j]
                    h_tyre_load[r, s, j] = table[b, bus_kernels.OUT_TYRE_LOAD + j]
                    h_damper_force[r, s, j] = unit_out[_U_FORCE, 4 * b + j]
                    h_current[r, s, j] = unit_out[_U_CURRENT, 4 * b + j]
                    h_voltage[r, s, j] = unit_out[_U_VOLTAGE, 4 * b + j]
                    h_power_load[r, s, j] = unit_out[_U_POWER_LOAD, 4 * b + j]
                h_roll[r, s] = table[b, bus_kernels.OUT_ROLL]
                h_pitch[r, s] = table[b, bus_kernels.OUT_PITCH]
                if motion:
                    h_forward_speed[r, s] = table[b, bus_kernels.OUT_FORWARD]
                    h_distance[r, s] = table[b, bus_kernels.OUT_X]
        for b in range(batch):
            for c in range(3):
                acceleration[c, lo + b, column] = table[b, bus_kernels.OUT_SPECIFIC_FORCE + c]
            acceleration[2, lo + b, column] -= gravity
            for j in range(4):
                current_buffer[lo + b, column, j] = unit_out[1, 4 * b + j]
                tyre_load_buffer[lo + b, column, j] = table[b, bus_kernels.OUT_TYRE_LOAD + j]
            commit_bus_member(b, values, new_values, status, new_status, event_time_s, new_event_time_s, time_s, dt)
        commit_units(shaft_speed, new_speed, current, new_current)
    return n


@njit(cache=True)
def commit_bus_member(b, values, new_values, status, new_status, event_time_s, new_event_time_s, time_s, dt):
    """Member ``b`` of the bus takes its state at t_k+1 (the compiled loops' end of a step)."""
    for i in range(values.shape[1]):
        values[b, i] = new_values[b, i]
    status[b] = new_status[b]
    event_time_s[b] = new_event_time_s[b]
    time_s[b] = time_s[b] + dt


@njit(cache=True)
def commit_units(shaft_speed, new_speed, current, new_current):
    """The units take their state at t_k+1: shaft speeds and currents (the compiled loops' end of a step)."""
    for i in range(shaft_speed.shape[0]):
        shaft_speed[i] = new_speed[i]
        current[i] = new_current[i]


def _batch_size(ehers: EhersParameters, seeds: Sequence[int] | None) -> int:
    parameter_batch = ehers.batch_shape[0] if ehers.batch_shape else 1
    if seeds is None:
        return parameter_batch
    if parameter_batch not in (1, len(seeds)):
        raise ParameterError(
            f"seeds has {len(seeds)} entries but the EHERS parameters a batch of {parameter_batch}; they must match"
        )
    return len(seeds)


class EpisodeHistories:
    """Histories of the scored window (``record=True``), preallocated: row r is step ``warmup_steps + r``.

    ``arrays()``: ``t_s`` (steps,) s; per recorded member (axis 1), ``imu_specific_force`` (steps, members, 3)
    m/s^2 (REP-145, gravity included), ``stroke`` m, ``stroke_rate`` m/s, ``tyre_load`` N (the bus's, not
    the scorer's placeholder), ``damper_force`` N, ``current`` A, ``voltage`` V, ``power_load`` W (steps,
    members, 4) and ``roll``, ``pitch`` rad (steps, members): 33 float64 per member-step (264 bytes), plus 8
    bytes per step for the time. A member whose bus model failed keeps being recorded (its scores are NaN):
    from its event on its rows are the bus's outputs of its frozen state (strokes, stroke rates, angles
    constant; tyre loads and specific force of that state on the road as it goes on) and those of its units
    driven by the frozen stroke rate; its ``tyre_load`` is the bus's, not the scorer's 1 N placeholder.
    """

    #: (name, trailing shape) in the order of :func:`_run_steps`' history arguments
    LAYOUT: tuple[tuple[str, tuple[int, ...]], ...] = (
        ("imu_specific_force", (3,)), ("stroke", (4,)), ("stroke_rate", (4,)), ("tyre_load", (4,)), ("roll", ()),
        ("pitch", ()), ("damper_force", (4,)), ("current", (4,)), ("voltage", (4,)), ("power_load", (4,)),
    )

    _BUS_FIELDS = frozenset(("imu_specific_force", "stroke", "stroke_rate", "tyre_load", "roll", "pitch"))

    #: (name, BusOutputs field) kept with ``motion=True`` (a drive): forward speed m/s, distance (the sprung
    #: CG's x, the route's distance on a straight road) m, (steps, members) each
    MOTION: tuple[tuple[str, str], ...] = (("forward_speed", "forward_speed"), ("distance", "position_x"))

    def __init__(self, steps: int, batch: int, members: Sequence[int] | None = None, motion: bool = False) -> None:
        chosen = list(range(batch)) if members is None else [int(m) for m in members]
        if not chosen or any(m < 0 or m >= batch for m in chosen) or len(set(chosen)) != len(chosen):
            raise ParameterError(f"record_members = {list(members)!r} is outside the allowed range: distinct "
                                 f"member indices in [0, {batch - 1}], at least one")
        self.members = np.array(chosen, dtype=np.int64)
        #: (batch,) column of each member in the arrays, -1 for a member not recorded
        self.slot = np.full(batch, -1, dtype=np.int64)
        self.slot[self.members] = np.arange(len(chosen))
        self._all = members is None
        self.t_s = np.empty(steps)
        self._arrays = {name: np.empty((steps, len(chosen)) + shape) for name, shape in self.LAYOUT}
        self._motion = {name: np.empty((steps if motion else 0, len(chosen))) for name, _ in self.MOTION}

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        return (self.t_s, *self._arrays.values(), *self._motion.values())

    def put(self, row: int, time_s: float, outputs, unit_out) -> None:
        """Row ``row`` from one step of the Python loop (BusOutputs and UnitOutputs of the batch)."""
        self.t_s[row] = time_s
        for name, _ in self.LAYOUT:
            source = getattr(outputs if name in self._BUS_FIELDS else unit_out, name)
            self._arrays[name][row] = source if self._all else source[self.members]
        for name, field_name in self.MOTION:
            if self._motion[name].shape[0]:
                source = getattr(outputs, field_name)
                self._motion[name][row] = source if self._all else source[self.members]

    def arrays(self) -> dict[str, np.ndarray]:
        motion = {name: array for name, array in self._motion.items() if array.shape[0]}
        if motion:  # a drive's: also the longitudinal specific force (a view of imu_specific_force)
            motion["longitudinal_specific_force"] = self._arrays["imu_specific_force"][:, :, 0]
        return {"t_s": self.t_s, **self._arrays, **motion}

    @property
    def nbytes(self) -> int:
        return self.t_s.nbytes + sum(array.nbytes for array in (*self._arrays.values(), *self._motion.values()))


def _no_history(batch: int) -> EpisodeHistories:
    """Empty histories for the compiled loop's calls that record nothing (one per batch size)."""
    if batch not in _NO_HISTORY:
        _NO_HISTORY[batch] = EpisodeHistories(0, batch)
    return _NO_HISTORY[batch]


_NO_HISTORY: dict[int, EpisodeHistories] = {}
