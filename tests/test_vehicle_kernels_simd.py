"""The vectorised batch kernels (issue 11): the same numbers as the engine before them, whatever the batch,
the member's place in it and the thread split; the generated mass solve is its generator's output."""
import json
from pathlib import Path

import numpy as np
import pytest

from ehers_cosim import engine, maneuver_runner
from ehers_cosim.engine import EpisodeConditions, run_episode
from ehers_optimizer.design_space import DesignSpace
from ehers_suspension.parameters import EhersParameters
from ehers_vehicle import mass_solve_codegen
from ehers_vehicle.parameters import load_bus_parameters

OLD = json.loads((Path(__file__).with_name("data_old_engine_scores.json")).read_text())
SCORES = ("a_xw", "a_yw", "a_zw", "a_v", "eng_w", "mean_power_w", "energy_j", "ltr_peak")


def _old_designs() -> EhersParameters:
    initial = EhersParameters()
    space = DesignSpace.around(initial, OLD["design_variables"])
    points = space.from_unit(np.array(OLD["design_unit_points"]))
    return initial.replace(**{name: points[:, i].copy() for i, name in enumerate(space.names)})


def test_generated_mass_solve_is_up_to_date():
    committed = Path(mass_solve_codegen.__file__).with_name("mass_solve.py").read_text()
    assert committed == mass_solve_codegen.source()


def test_scores_match_the_engine_before_the_simd_kernels():
    """Six designs over the study's design space (corners, centre, mixed), class C, against the scores the
    engine of commit OLD["commit"] gave (tests/old_engine_scores.py made the fixture): within 1e-10
    relative. The old kernel used libm; the new one its own functions (<= 1-2 ulp apart), and the RK4
    step is the same sequence of operations otherwise."""
    conditions = EpisodeConditions(**OLD["conditions"])
    result = run_episode(conditions, _old_designs())
    assert (result.status == 0).all()
    for name in SCORES:
        np.testing.assert_allclose(getattr(result.scores, name), OLD["scores"][name], rtol=1e-10, atol=0.0,
                                   err_msg=name)


def test_maneuvers_match_the_engine_before_the_simd_kernels():
    """Steering (sin/cos of steer and of a growing yaw, large slip angles): a fishhook to wheel lift and a
    gentle J-turn, peak values and the final state against the old engine's (1e-10 relative; the final
    state's near-zero components by an absolute 1e-12 of the state's scale)."""
    initial, bus = EhersParameters(), load_bus_parameters()
    fish = OLD["fishhook"]
    outcome = maneuver_runner.run("fishhook", initial, bus, start_s=fish["start_s"], duration_s=fish["duration_s"])
    history = outcome.histories
    assert int(history.status[0]) == fish["status"]
    assert history.peak_abs_roll_rad[0] == pytest.approx(fish["peak_abs_roll_rad"], rel=1e-10)
    assert history.peak_abs_roll_rate_rad_s[0] == pytest.approx(fish["peak_abs_roll_rate_rad_s"], rel=1e-10)
    assert outcome.ltr_peak[0] == pytest.approx(fish["ltr_peak"], rel=1e-10)
    final = np.array(fish["final_state"])
    np.testing.assert_allclose(history.final_state.values[0], final, rtol=1e-10, atol=1e-12 * np.abs(final).max())
    turn = OLD["jturn"]
    outcome = maneuver_runner.run("jturn", initial, bus, amplitude_deg=turn["amplitude_deg"], start_s=turn["start_s"],
                                  duration_s=turn["duration_s"])
    assert outcome.histories.peak_abs_roll_rad[0] == pytest.approx(turn["peak_abs_roll_rad"], rel=1e-10)
    final = np.array(turn["final_state"])
    np.testing.assert_allclose(outcome.histories.final_state.values[0], final, rtol=1e-10,
                               atol=1e-12 * np.abs(final).max())


def test_a_member_is_bit_identical_alone_in_a_batch_and_on_either_thread(monkeypatch):
    """Batch 70 (two threads: members 0..35 and 36..69, vector bodies and remainder iterations) against the
    same batch in one range, and member 37 against a batch of one: exactly equal scores."""
    conditions = EpisodeConditions(duration_s=2.1, warmup_s=0.1, road_class="C", seed=3)  # (Wd settles in 2.1 s)
    designs = _old_designs()
    rows = [i % 6 for i in range(70)]
    batch = designs.replace(**{name: np.asarray(getattr(designs, name))[rows].copy()
                               for name in OLD["design_variables"]})
    assert engine._member_ranges(70) == [(0, 36), (36, 70)]
    threaded = run_episode(conditions, batch)
    monkeypatch.setattr(engine, "THREAD_MIN_BATCH", 10**9)
    single = run_episode(conditions, batch)
    alone = run_episode(conditions, batch.select(37))
    for name in SCORES:
        np.testing.assert_array_equal(getattr(threaded.scores, name), getattr(single.scores, name), err_msg=name)
        assert getattr(alone.scores, name)[0] == getattr(single.scores, name)[37], name


def test_a_mass_matrix_varying_outside_the_generated_entries_is_refused(monkeypatch):
    """The generated mass solve has stroke terms only on VARYING_LOWER: a bus whose mass polynomial varies
    on another entry is refused by name (here: the generated set without its first entry, 31 = M[3, 1])."""
    from ehers_common.validation import ParameterError
    from ehers_vehicle import bus as bus_module

    monkeypatch.setattr(bus_module, "VARYING_LOWER", bus_module.VARYING_LOWER[1:])
    with pytest.raises(ParameterError, match=r"mass matrix entries \[31\] \(flat, 10 x 10\) vary with the strokes"):
        bus_module.BusModel(load_bus_parameters())


def _stage_rows(batch: int, seed: int):
    """A structure-of-arrays work space (kernels.advance's rows) with varied states of a constant-speed ride
    (no brake): strokes, rates, attitude, body rates, steer on some members."""
    from ehers_vehicle import kernels
    from ehers_vehicle.bus import BusModel

    model = BusModel(load_bus_parameters(), batch=batch)
    rng = np.random.default_rng(seed)
    soa = np.zeros((kernels.N_SOA_ROWS, batch))
    soa[kernels._XA + 2] = model.geometry.sprung_cg_height_m
    soa[kernels._XA + 3:kernels._XA + 6] = rng.normal(0.0, 0.02, (3, batch))
    soa[kernels._XA + 6:kernels._XA + 10] = rng.normal(0.0, 0.02, (4, batch))
    soa[kernels._XA + 10] = 19.4 + rng.normal(0.0, 0.05, batch)
    soa[kernels._XA + 11:kernels._XA + 16] = rng.normal(0.0, 0.05, (5, batch))
    soa[kernels._XA + 16:kernels._XA + 20] = rng.normal(0.0, 0.2, (4, batch))
    soa[kernels._XA + 20] = rng.normal(0.0, 0.01, batch)
    soa[kernels._Q_START:kernels._Q_START + 4] = rng.normal(0.0, 0.01, (4, batch))
    soa[kernels._RATE:kernels._RATE + 4] = rng.normal(0.0, 0.1, (4, batch))
    soa[kernels._FORCE:kernels._FORCE + 4] = rng.normal(0.0, 2000.0, (4, batch))
    soa[kernels._STEER] = rng.normal(0.0, 0.1, batch) * (rng.random(batch) < 0.5)
    soa[kernels._SETPOINT] = soa[kernels._XA + 10] + rng.normal(0.0, 0.01, batch)
    return model, soa


def _run_stage(soa, model, rolling_front):
    from ehers_vehicle import kernels

    rows = lambda first, n: tuple(soa[first + i] for i in range(n))  # noqa: E731
    k, out = np.zeros((21, soa.shape[1])), np.zeros((kernels.N_OUTPUT_ROWS, soa.shape[1]))
    kernels._derivative_lanes(0, soa.shape[1], rows(kernels._XA, 21), rows(kernels._Q_START, 4),
                              rows(kernels._RATE, 4), rows(kernels._FORCE, 4), soa[kernels._STEER],
                              soa[kernels._SETPOINT], tuple(k), tuple(out), *model._tables, rolling_front)
    return k, out


def test_the_rolling_front_stage_gives_the_general_stage_numbers():
    """The rolling-front variant of an RK4 stage (front corners without longitudinal force: their Fx = 0 and
    G_yk = 1 exactly, their longitudinal curves skipped) gives the general variant's derivatives and outputs
    to the bit, steer included; the stage check allows it only while no member brakes."""
    from ehers_vehicle import kernels

    model, soa = _stage_rows(23, seed=5)  # (5 vector bodies and 3 remainder iterations)
    corner, scalars = model._tables[0], model._tables[2]
    x_rows = tuple(soa[kernels._XA + i] for i in range(21))
    assert kernels._front_rolls(0, 23, x_rows, soa[kernels._SETPOINT], corner, scalars)
    general, rolling = _run_stage(soa, model, None), _run_stage(soa, model, True)
    for name, a, b in (("derivative", general[0], rolling[0]), ("outputs", general[1], rolling[1])):
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert np.abs(general[0][10:20]).max() > 0.0  # (a real derivative: accelerations)
    soa[kernels._SETPOINT, 17] = 0.0  # member 17 asked to stop: service brakes on all four corners
    assert not kernels._front_rolls(0, 23, x_rows, soa[kernels._SETPOINT], corner, scalars)
    assert kernels._front_rolls(0, 17, x_rows, soa[kernels._SETPOINT], corner, scalars)  # (the others)
    general, rolling = _run_stage(soa, model, None), _run_stage(soa, model, True)
    assert not np.array_equal(general[0][:, 17], rolling[0][:, 17])  # (the braking front tyres' Fx is missing)
    others = np.arange(23) != 17
    np.testing.assert_array_equal(general[0][:, others], rolling[0][:, others])
