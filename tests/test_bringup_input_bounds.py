"""The input bounds of the topic contract (topics.INPUT_BOUNDS, check_field, step_of_stamp) and the in-process
rule for a failed bus model (engine.without_failed_members); the faults on real processes are in
tests/test_graph_faults.py."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ehers_cosim import engine
from ehers_road import episode_road
from ehers_interfaces import topics
from ehers_metrics.episode_scorer import EpisodeScores
from ehers_vehicle.parameters import BusParameters

#: Every input a node takes from outside, by (topic, field): the fields of each topic's contract.
INPUTS = {(topics.ROAD, "position"), (topics.ROAD, "velocity"), (topics.DAMPER_FORCE, "effort"),
          (topics.GENERATOR, "position"), (topics.GENERATOR, "velocity"), (topics.GENERATOR, "effort"),
          (topics.STEER_COMMAND, "data"), (topics.LOAD_RESISTANCE_COMMAND, "data")}


def test_every_input_field_has_one_documented_bound():
    assert set(topics.INPUT_BOUNDS) == INPUTS
    for bound in topics.INPUT_BOUNDS.values():
        assert bound.low < bound.high and bound.reason and bound.unit
        assert math.isfinite(bound.low) and math.isfinite(bound.high)  # so +-inf are refused too


@pytest.mark.parametrize("key", sorted(INPUTS))
def test_check_field_takes_the_bounds_and_refuses_one_step_beyond(key):
    topic, field = key
    bound = topics.INPUT_BOUNDS[key]
    inside = np.array([bound.low, bound.high, bound.low, bound.high])
    assert topics.check_field(inside, topic, field, 7) is inside
    with np.errstate(over="ignore"):  # beyond the largest float (the command's open bound) is inf
        beyond = (np.nextafter(bound.high, math.inf), np.nextafter(bound.low, -math.inf), math.nan, math.inf)
    for corner, bad in enumerate(beyond):
        values = inside.copy()
        values[corner] = bad
        with pytest.raises(topics.InputFault) as caught:
            topics.check_field(values, topic, field, 7)
        fault = caught.value
        assert fault.values == {"fault_topic": topic, "fault_field": field, "fault_corner": topics.CORNERS[corner],
                                "fault_value": repr(float(bad)), "fault_step": 7}
        assert f"corner {topics.CORNERS[corner]} = {float(bad)!r} at step 7" in str(fault)


def test_a_single_value_is_for_all_corners():
    with pytest.raises(topics.InputFault, match="corner all = -5.0 at step 3"):
        topics.check_field(np.array([-5.0]), topics.LOAD_RESISTANCE_COMMAND, "data", 3)


def test_the_roughest_road_the_bench_generates_is_within_the_road_bounds():
    """The reason given for the road bounds: class H at 60 m/s and the smallest step stay well inside."""
    bus = BusParameters()
    conditions = engine.EpisodeConditions(speed_mps=60.0, road_class="H", duration_s=0.3, warmup_s=0.0,
                                          step_s=1e-5, seed=1)
    elevations, rates = episode_road.episode_road(conditions, bus.wheelbase_m, bus.track_front_m, conditions.seed)
    for field, values in (("position", elevations), ("velocity", rates)):
        bound = topics.INPUT_BOUNDS[(topics.ROAD, field)]
        assert np.abs(values).max() < 0.2 * bound.high, field


def test_a_stamp_off_a_step_or_past_the_episode_is_no_step():
    assert topics.step_of_stamp(topics.ROAD, 6_000_000, 2_000_000, 10) == 3
    for stamp in (6_000_001, 5_999_999, 20_000_000, -2_000_000):
        with pytest.raises(topics.InputFault, match=f"stamp t = {stamp} ns matches no step"):
            topics.step_of_stamp(topics.ROAD, stamp, 2_000_000, 10)


def test_failed_members_get_nan_scores_and_ok_false():
    scores = EpisodeScores(*(np.array([1.0, 2.0, 3.0]) * (i + 1) for i in range(8)))
    status = np.array([0, 1, 2], dtype=np.int8)
    masked = engine.without_failed_members(scores, status)
    assert masked.member(0) == scores.member(0)
    assert all(math.isnan(value) for m in (1, 2) for value in masked.member(m).values())
    result = engine.EpisodeResult(scores=masked, status=status, wall_time_s=0.0)
    assert result.ok.tolist() == [True, False, False]
    assert engine.without_failed_members(scores, np.zeros(3, dtype=np.int8)) is scores


@pytest.mark.parametrize("size", [1, 16, 17, 80])
def test_check_field_refuses_a_bad_value_anywhere_in_a_long_array(size):
    """Short arrays are checked value by value, long ones (a batch's 4 B corners) by reductions: the same rule."""
    bound = topics.INPUT_BOUNDS[(topics.DAMPER_FORCE, "effort")]
    inside = np.linspace(bound.low, bound.high, size)
    assert topics.check_field(inside, topics.DAMPER_FORCE, "effort", 3) is inside
    for bad in (math.nan, math.inf, np.nextafter(bound.high, math.inf)):
        values = inside.copy()
        values[size - 1] = bad
        with pytest.raises(topics.InputFault, match="at step 3"):
            topics.check_field(values, topics.DAMPER_FORCE, "effort", 3)


def test_check_field_takes_values_whose_sum_overflows():
    """The short-array check sums the values (a NaN or inf makes the sum non-finite): finite values within the
    bounds whose sum overflows (the command's bound is the largest float) are still accepted, value by value."""
    values = np.full(4, 1e308)
    assert topics.check_field(values, topics.LOAD_RESISTANCE_COMMAND, "data", 2) is values
