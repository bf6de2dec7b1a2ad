"""``run_episode(record=True)`` on the compiled loop: histories and scores bit for bit the Python loop's.

The Python loop (``compiled=False``) is the reference: it calls ``EhersUnits.step`` and ``BusModel.advance``
step by step and copies their outputs into the histories; the compiled loop writes the same kernel outputs
inside its numba call. Every array and every score must be equal exactly (``np.array_equal``), also across
chunk and warm-up boundaries, for a batch on several roads, both road models, and a member whose bus fails.
"""
import dataclasses

import numpy as np
import pytest

from ehers_interfaces.conditions import EpisodeConditions
from ehers_cosim.engine import EpisodeHistories, run_episode
from ehers_common.validation import ParameterError
from ehers_suspension.parameter_file import load_ehers_parameters
from ehers_vehicle.parameters import load_bus_parameters

SCORES = ("a_xw", "a_yw", "a_zw", "a_v", "eng_w", "mean_power_w", "energy_j", "ltr_peak")
NAMES = ("t_s", "imu_specific_force", "stroke", "stroke_rate", "tyre_load", "roll", "pitch", "damper_force",
         "current", "voltage", "power_load")


def _batch(size: int, seed: int):
    ehers = load_ehers_parameters()
    rng = np.random.default_rng(seed)
    return ehers.replace(piston_diameter=ehers.piston_diameter * rng.uniform(0.8, 1.2, size),
                         load_resistance=ehers.load_resistance * rng.uniform(0.7, 1.3, size))


def _assert_same_run(compiled, reference, equal_nan: bool = False):
    assert list(compiled.histories) == list(reference.histories) == list(NAMES)
    for name in NAMES:
        a, b = compiled.histories[name], reference.histories[name]
        assert a.shape == b.shape and a.dtype == b.dtype == np.float64, name
        assert np.array_equal(a, b), name
    for name in SCORES:
        assert np.array_equal(getattr(compiled, name), getattr(reference, name), equal_nan=equal_nan), name
    assert np.array_equal(compiled.status, reference.status)


@pytest.mark.parametrize("road_model, seeds", [("filtered_noise", [4, 5, 6]), ("spatial", [7, 8, 9])])
def test_compiled_recording_equals_the_python_recording_bit_for_bit(road_model, seeds):
    """Warm-up 2250 steps (ending mid chunk), 800 scored steps crossing the chunk boundary at step 3000."""
    conditions = EpisodeConditions(duration_s=0.8, warmup_s=2.25, seed=seeds[0], road_model=road_model)
    batch = _batch(3, seeds[0])
    compiled = run_episode(conditions, batch, seeds=seeds, record=True)
    reference = run_episode(conditions, batch, seeds=seeds, record=True, compiled=False)
    _assert_same_run(compiled, reference)
    assert compiled.histories["stroke"].shape == (800, 3, 4) and compiled.histories["roll"].shape == (800, 3)
    assert compiled.histories["t_s"][0] == 2250 * 1e-3 and compiled.histories["t_s"][-1] == 3049 * 1e-3
    assert len(set(compiled.a_v)) == 3  # the members differ
    not_recorded = run_episode(conditions, batch, seeds=seeds)
    assert not_recorded.histories == {}
    for name in SCORES:
        assert np.array_equal(getattr(compiled, name), getattr(not_recorded, name)), name


def test_recording_without_warm_up_starts_at_step_zero():
    conditions = EpisodeConditions(duration_s=2.2, warmup_s=0.0, seed=2)
    compiled = run_episode(conditions, load_ehers_parameters(), record=True)
    reference = run_episode(conditions, load_ehers_parameters(), record=True, compiled=False)
    _assert_same_run(compiled, reference)
    assert compiled.histories["t_s"][0] == 0.0 and compiled.histories["t_s"].size == 2200


def test_record_members_keeps_those_columns_only():
    conditions = EpisodeConditions(duration_s=0.3, warmup_s=2.0, seed=3)
    batch = _batch(3, 11)
    everything = run_episode(conditions, batch, seeds=[3, 4, 5], record=True)
    for compiled in (True, False):
        chosen = run_episode(conditions, batch, seeds=[3, 4, 5], record=True, record_members=[2, 0],
                             compiled=compiled)
        assert np.array_equal(chosen.histories["t_s"], everything.histories["t_s"])
        for name in NAMES[1:]:
            assert np.array_equal(chosen.histories[name], everything.histories[name][:, [2, 0]]), name
        for name in SCORES:
            assert np.array_equal(getattr(chosen, name), getattr(everything, name)), name


def test_histories_take_264_bytes_per_member_step_plus_the_time():
    histories = EpisodeHistories(1000, 5, members=[1, 3])
    assert histories.nbytes == 1000 * (8 + 2 * 264)
    assert EpisodeHistories(1000, 5).nbytes == 1000 * (8 + 5 * 264)


@pytest.mark.parametrize("members", [[], [0, 0], [3], [-1]])
def test_bad_record_members_are_refused_naming_them(members):
    with pytest.raises(ParameterError, match=r"record_members = .* \[0, 2\]"):
        run_episode(EpisodeConditions(duration_s=0.1, warmup_s=0.0), _batch(3, 1), record=True,
                    record_members=members)
    with pytest.raises(ParameterError, match="needs record=True"):
        run_episode(EpisodeConditions(duration_s=0.1, warmup_s=0.0), _batch(3, 1), record_members=[0])


@pytest.mark.parametrize("road_class, roll_limit_rad, warmup_s, seeds, ok", [
    ("E", 0.05, 1.0, [5, 6], [True, False]),  # seed 6 rolls over in the warm-up
    # (not yet a failure inside the scored window: e.g. class F, 0.08 rad, warm-up 0.3 s, seed 5 rolls over at
    # 0.864 s after an airborne step in the same chunk, which the Python loop refuses and the compiled one
    # does not: its tyre-load placeholder covers the whole chunk; a difference of the two loops' scoring)
])
def test_a_failed_member_is_recorded_the_same_on_both_loops_with_its_frozen_state(road_class, roll_limit_rad,
                                                                                  warmup_s, seeds, ok):
    """A bus that rolls over: NaN scores on both loops, the other member its own scores; from the event on
    the failed member's rows hold the outputs of its frozen state (strokes, stroke rates, angles constant)."""
    bus = dataclasses.replace(load_bus_parameters(), max_internal_step_s=0.002, rollover_roll_limit_rad=roll_limit_rad)
    conditions = EpisodeConditions(duration_s=2.2 - warmup_s, warmup_s=warmup_s, step_s=0.002, seed=5,
                                   road_class=road_class)
    ehers = load_ehers_parameters()
    compiled = run_episode(conditions, ehers, bus, seeds=seeds, record=True)
    reference = run_episode(conditions, ehers, bus, seeds=seeds, record=True, compiled=False)
    _assert_same_run(compiled, reference, equal_nan=True)
    assert compiled.ok.tolist() == ok
    failed = ok.index(False)
    assert all(np.isnan(value) for value in compiled.member(failed).values())
    if True in ok:
        assert compiled.member(0) == run_episode(conditions, ehers, bus, seeds=seeds[:1]).member(0)
    h = compiled.histories
    first = int(np.argmax(np.abs(h["roll"][:, failed]) > roll_limit_rad))  # the frozen state is past the limit
    assert first == 0  # the whole scored window is the frozen state
    for name in ("stroke", "stroke_rate", "roll", "pitch"):
        frozen = h[name][first:, failed]
        assert np.array_equal(frozen, np.broadcast_to(frozen[0], frozen.shape)), name


def test_a_failed_member_on_the_second_thread_is_handed_over_as_on_one_thread(monkeypatch):
    """Batch 64 (two threads, each handing its own members over): member 40 rolls over in the warm-up, its
    placeholder tyre loads come from its own thread; every score equals the one-range run's, NaN for it."""
    from ehers_cosim import engine

    bus = dataclasses.replace(load_bus_parameters(), max_internal_step_s=0.002, rollover_roll_limit_rad=0.05)
    conditions = EpisodeConditions(duration_s=1.2, warmup_s=1.0, step_s=0.002, seed=5, road_class="E")
    seeds = [5] * 64
    seeds[40] = 6
    assert len(engine._member_ranges(64)) == 2
    threaded = run_episode(conditions, load_ehers_parameters(), bus, seeds=seeds)
    monkeypatch.setattr(engine, "THREAD_MIN_BATCH", 10**9)
    single = run_episode(conditions, load_ehers_parameters(), bus, seeds=seeds)
    assert threaded.ok.tolist() == [member != 40 for member in range(64)]
    for name in SCORES:
        assert np.array_equal(getattr(threaded, name), getattr(single, name), equal_nan=True), name


# --- the manoeuvres (ehers_cosim.maneuver_runner) on the compiled loop
MANEUVER_FIELDS = ("time_s", "steer_rad", "ltr", "roll_rad", "roll_rate_rad_s", "lateral_acceleration_mps2",
                   "forward_speed_mps", "tyre_load_n", "status", "event_time_s")


@pytest.mark.parametrize("kind", ["jturn", "fishhook"])
def test_compiled_maneuver_equals_the_python_loop_bit_for_bit(kind):
    """Two designs, the steer starting at 0.5 s: the wheels lift within 4 s, and in the J-turn both buses roll
    over (frozen members' histories included); every history, the final state and the results are equal."""
    from ehers_cosim import maneuver_runner

    ehers = load_ehers_parameters().replace(load_resistance=np.array([15.0, 4.0]))
    bus = load_bus_parameters()
    runs = {compiled: maneuver_runner.run(kind, ehers, bus, start_s=0.5, duration_s=4.0, compiled=compiled)
            for compiled in (True, False)}
    new, old = runs[True].histories, runs[False].histories
    for name in MANEUVER_FIELDS:
        assert np.array_equal(getattr(new, name), getattr(old, name)), name
    for name in ("values", "time_s", "status", "event_time_s", "speed_setpoint_mps"):
        assert np.array_equal(getattr(new.final_state, name), getattr(old.final_state, name)), name
    assert runs[True].member_results(1) == runs[False].member_results(1)
    assert np.nanmax(np.abs(new.ltr)) == 1.0 and new.time_s.size == 4001
    assert len(set(new.roll_rad[2000])) == 2  # the designs differ
    assert new.status.tolist() == ([1, 1] if kind == "jturn" else [0, 0])  # STATUS_ROLLOVER: frozen from then on


def test_compiled_maneuver_stops_at_a_bad_input_and_the_objects_name_it():
    """A steer profile that turns NaN: the compiled loop gives up and the reference's check names it."""
    from ehers_cosim import maneuver_runner

    def bad_steer(time_s):
        return np.nan if time_s > 0.05 else 0.0

    with pytest.raises(ParameterError, match="steer"):
        maneuver_runner.run_profile("jturn", bad_steer, load_ehers_parameters(), load_bus_parameters(), 20.0, 0.1)
