"""Members on the same road seed share one generated road (ehers_cosim.engine._RoadWindows).

A road depends only on its seed, so generating it once per distinct seed instead of once per member must
give every member the numbers it had on a road of its own: checked to the bit against runs where every
member is on one seed (``seeds=None``), for one shared seed and for a mix of seeds in any order.
"""
import dataclasses

import numpy as np
import pytest

from ehers_cosim.engine import run_episode
from ehers_interfaces.conditions import EpisodeConditions
from ehers_suspension.parameter_file import load_ehers_parameters
from ehers_suspension.parameters import EhersParameters

#: 2.2 s of warm-up (the shortest the ISO 2631-1 weightings accept) + 0.3 s scored.
SHORT = EpisodeConditions(duration_s=0.3, warmup_s=2.2)
BATCH = 6


def _designs() -> EhersParameters:
    base = load_ehers_parameters()
    resistances = np.linspace(0.7, 1.3, BATCH) * base.load_resistance
    return EhersParameters.stack([base.replace(load_resistance=float(value)) for value in resistances])


def _score_arrays(result) -> dict[str, np.ndarray]:
    return {field.name: np.asarray(getattr(result.scores, field.name))
            for field in dataclasses.fields(result.scores)}


def _assert_members_equal(result, reference, members) -> None:
    np.testing.assert_array_equal(result.status[members], reference.status[members])
    for name, values in _score_arrays(result).items():
        np.testing.assert_array_equal(values[members], _score_arrays(reference)[name][members], err_msg=name)


@pytest.fixture(scope="module")
def designs() -> EhersParameters:
    return _designs()


@pytest.fixture(scope="module")
def one_road_each_seed(designs):
    """For each seed, the batch on that seed's road (seeds=None): the reference numbers."""
    return {seed: run_episode(dataclasses.replace(SHORT, seed=seed), designs) for seed in (1, 2, 5)}


def test_every_member_on_one_seed_equals_the_default_road(designs, one_road_each_seed):
    result = run_episode(dataclasses.replace(SHORT, seed=99), designs, seeds=[2] * BATCH)
    _assert_members_equal(result, one_road_each_seed[2], np.arange(BATCH))


def test_a_mix_of_seeds_gives_each_member_its_own_seeds_numbers(designs, one_road_each_seed):
    seeds = [5, 1, 5, 2, 1, 5]
    result = run_episode(SHORT, designs, seeds=seeds)
    for seed, reference in one_road_each_seed.items():
        members = np.flatnonzero(np.asarray(seeds) == seed)
        _assert_members_equal(result, reference, members)
    # the roads differ, so do the scores (the check above is not vacuous)
    assert result.a_v[0] != result.a_v[1]
