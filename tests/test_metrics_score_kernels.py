"""The compiled streaming updates (ehers_metrics.score_kernels): numpy's numbers bit for bit, any member split."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from ehers_common.validation import ParameterError
from ehers_metrics.comfort import ComfortAccumulator, running_rms
from ehers_metrics.energy import EnergyAccumulator
from ehers_metrics.episode_scorer import METRIC_CHUNK_STEPS, EpisodeScorer, ScoringWindow
from ehers_metrics.score_kernels import pairwise_sum
from ehers_metrics.weighting_digital import design_weighting_sos

FS_HZ = 1000.0


@pytest.mark.parametrize("count", [0, 1, 7, 8, 127, 128, 129, 1000, 4097, 100_003])
def test_pairwise_sum_is_numpys_sum_bit_for_bit(count):
    values = np.random.default_rng(count).standard_normal(count + 5) * 1e3
    assert pairwise_sum(values, 5, count) == values[5:].sum()


def test_one_chunk_gives_the_batch_functions_bits():
    """One chunk of 1000 samples: the accumulator's r.m.s., peak and MTVV are those of the numpy batch
    functions over scipy.signal.sosfilt's weighting exactly (the same operations in the same order)."""
    ax, ay, az = np.random.default_rng(3).standard_normal((3, 4, 1000)) * np.array([0.3, 0.2, 0.6])[:, None, None]
    stream = ComfortAccumulator(FS_HZ, batch_shape=(4,))
    stream.settled_sample_count = 10_000  # (a chunk after a warm-up: no settling check)
    stream.update(ax, ay, az)
    result = stream.result()
    for axis, (values, name) in enumerate(zip((ax, ay, az), ("Wd", "Wd", "Wk"))):
        sos = design_weighting_sos(name, FS_HZ)
        weighted, _ = signal.sosfilt(sos, values, axis=-1, zi=signal.sosfilt_zi(sos)[:, None, :] * values[None, :, :1])
        assert np.array_equal(result.weighted_rms[:, axis], np.sqrt((weighted**2).sum(axis=-1) / 1000))
        assert np.array_equal(result.peak[:, axis], np.abs(weighted).max(axis=-1))
        assert np.array_equal(result.mtvv[:, axis], running_rms(weighted, FS_HZ).max(axis=-1))
        np.testing.assert_allclose(result.vdv[:, axis], ((weighted**4).sum(axis=-1) / FS_HZ) ** 0.25, rtol=1e-14)


def test_energy_with_a_resistance_per_step_is_r_i_squared_summed():
    """The scorer's ENG with the load resistance changing within a chunk (semi-active): P_k = sum R_k I_k^2."""
    rng = np.random.default_rng(8)
    window = ScoringWindow(step_s=1e-3, warmup_steps=0, total_steps=600, comfort_k=(1.4, 1.4, 1.0))
    scorer = EpisodeScorer(window, 9.81, batch=3)
    currents, resistance = rng.standard_normal((3, 600, 4)), rng.uniform(5.0, 30.0, (3, 600, 4))
    loads = rng.uniform(1e4, 2e4, (3, 600, 4))
    for k in range(600):
        scorer.add_step(np.tile([0.0, 0.0, 9.81], (3, 1)), currents[:, k], resistance[:, k], loads[:, k])
    power = (resistance * currents**2).sum(axis=-1)
    energy = scorer._energy.result()
    assert np.array_equal(energy.eng_w, np.sqrt(((power / 4) ** 2).sum(axis=-1) / 600))
    assert np.array_equal(energy.energy_j, power.sum(axis=-1) * 1e-3)


def _filled_scorer(batch: int, rng: np.random.Generator, steps: int) -> EpisodeScorer:
    scorer = EpisodeScorer(ScoringWindow(1e-3, 1000, 3000, (1.4, 1.4, 1.0)), 9.81, batch=batch)
    acceleration, current, resistance, tyre_load, offset = scorer.buffers()
    acceleration[:, :, :steps] = rng.standard_normal((3, batch, steps))
    current[:, :steps] = rng.standard_normal((batch, steps, 4))
    resistance[:, :steps] = 12.0
    tyre_load[:, :steps] = rng.uniform(1e4, 2e4, (batch, steps, 4))
    return scorer


def test_a_hand_over_split_into_member_ranges_gives_the_same_bits():
    """drain_members on disjoint ranges (the engine's two threads), the rest by steps_added: every score of
    a whole-batch hand-over, bit for bit; a range twice or a hand-over not due is refused."""
    batch = 9
    scores = []
    for split in ([], [(0, 4), (4, 9)], [(5, 9)], [(2, 3), (6, 8)]):
        rng = np.random.default_rng(21)
        scorer = _filled_scorer(batch, rng, METRIC_CHUNK_STEPS)
        for chunk in range(3):
            for lo, hi in split:
                scorer.drain_members(lo, hi, METRIC_CHUNK_STEPS)
            scorer.steps_added(METRIC_CHUNK_STEPS)
            acceleration, current, _, tyre_load, _ = scorer.buffers()
            acceleration[...] = rng.standard_normal(acceleration.shape)
            current[...] = rng.standard_normal(current.shape)
            tyre_load[...] = rng.uniform(1e4, 2e4, tyre_load.shape)
        scores.append(scorer.result())
    for other in scores[1:]:
        for name in ("a_xw", "a_yw", "a_zw", "a_v", "eng_w", "mean_power_w", "energy_j", "ltr_peak"):
            assert np.array_equal(getattr(other, name), getattr(scores[0], name)), name
    scorer = _filled_scorer(batch, np.random.default_rng(1), METRIC_CHUNK_STEPS)
    with pytest.raises(ValueError, match="no hand-over"):
        scorer.drain_members(0, batch, 10)  # 10 steps end no chunk
    scorer.drain_members(0, 5, METRIC_CHUNK_STEPS)
    scorer.drain_members(3, 9, METRIC_CHUNK_STEPS)
    with pytest.raises(RuntimeError, match="twice"):
        scorer.steps_added(METRIC_CHUNK_STEPS)


def test_a_bad_input_in_a_members_range_is_named():
    rng = np.random.default_rng(4)
    scorer = EpisodeScorer(ScoringWindow(1e-3, 0, 3000, (1.4, 1.4, 1.0)), 9.81, batch=6)
    acceleration, current, resistance, tyre_load, _ = scorer.buffers()
    acceleration[...], current[...], resistance[...] = 0.1, 1.0, 12.0
    tyre_load[...] = rng.uniform(1e4, 2e4, tyre_load.shape)
    current[4, 17, 2] = np.nan
    scorer.drain_members(0, 3, METRIC_CHUNK_STEPS)  # members 0..2 are fine
    with pytest.raises(ParameterError, match="currents contain NaN"):
        scorer.drain_members(3, 6, METRIC_CHUNK_STEPS)
    current[4, 17, 2] = 1.0
    tyre_load[5, 3] = -tyre_load[5, 3]
    with pytest.raises(ParameterError, match="airborne"):
        scorer.drain_members(3, 6, METRIC_CHUNK_STEPS)
    with pytest.raises(ParameterError, match="load_resistance_ohm"):
        EnergyAccumulator(1e-3, batch_shape=(2,)).update(np.ones((2, 5, 4)), np.array([[1.0], [-2.0]]))
