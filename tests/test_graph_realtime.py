"""Real-time mode at the paper's 1 kHz step with the HIL stand-ins: ``examples/external_rig.py`` in place of
ehers_units and ``examples/semi_active_controller.py`` commanding the load resistance.

The late-step count depends on the machine and its load, so it is reported, not asserted: it is written to
the test output (pytest's terminal, whatever the capture mode) and to the junit properties
(``record_property``); bench/graph_rate.py measures it against the code before. What is asserted is what
real-time mode guarantees: every step taken, in order, the lateness figures consistent, the ride scored.
The graph runs in four processes and with its nodes in one (the lighter: the rig's HIL configuration); both
at normal scheduling (``realtime_priority`` 0: a test takes no real-time priority on a shared machine).
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from ehers_interfaces.conditions import EpisodeConditions
from ehers_bringup.graph import Graph
from ehers_bringup.launch import wait_for_line
from process_tools import end_process

ROOT = Path(__file__).resolve().parents[1]
CONDITIONS = EpisodeConditions(duration_s=2.0, warmup_s=1.0, step_s=0.001, seed=7)


def _report(request, text: str) -> None:
    """A line in pytest's terminal output even while output is captured."""
    capture = request.config.pluginmanager.getplugin("capturemanager")
    reporter = request.config.pluginmanager.getplugin("terminalreporter")
    with capture.global_and_fixture_disabled():
        reporter.write_line(text)


@pytest.mark.parametrize("one_process", [False, True], ids=["four processes", "one process"])
def test_real_time_episode_at_1_khz_with_the_external_rig_reports_late_steps(tmp_path, request, record_property,
                                                                             one_process):
    # the metrics node waits for a rig that a loaded machine slows down (its answers queue up, none is lost):
    # a slow machine gives more late steps, never a failed episode
    with Graph(without=["ehers_units"], log_dir=tmp_path / "logs", one_process=one_process,
               parameters={"metrics": {"result_timeout_s": 3600.0}}) as graph:
        outside = [subprocess.Popen([sys.executable, str(ROOT / "examples" / f"{name}.py"), *arguments],
                                    env=graph.environment, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                    start_new_session=True)
                   for name, arguments in (("external_rig", []), ("semi_active_controller", ["--units-node", "external_rig"]))]
        try:
            wait_for_line(outside[1], "connected", timeout_s=120.0)
            result = graph.run_episode(CONDITIONS, mode="realtime", timeout_s=1800.0)
        finally:
            for process in outside:
                end_process(process, timeout_s=10.0)
    steps = CONDITIONS.total_steps
    assert result["state"] == "finished" and result["realtime"] == "true" and result["steps"] == steps
    assert result["realtime_priority"] == 0  # normal scheduling, as asked
    late = int(result["late_steps"])
    assert 0 <= late <= steps
    assert 0.0 <= result["jitter_p99_s"] <= result["jitter_max_s"]
    assert math.isfinite(result["a_v"]) and result["a_v"] > 0.0 and result["ENG"] > 0.0  # the rig's currents
    figures = {"late_steps": late, "steps": steps, "late_share": late / steps,
               "jitter_p99_ms": result["jitter_p99_s"] * 1e3, "jitter_max_ms": result["jitter_max_s"] * 1e3}
    for name, value in figures.items():
        record_property(name, value)
    where = "one process" if one_process else "four processes"
    _report(request, f"\nreal time 1 kHz, external rig + controller, graph in {where}: {late} late steps of {steps} "
                     f"({100 * late / steps:.2f} %), step-start jitter p99 {figures['jitter_p99_ms']:.3f} ms, "
                     f"max {figures['jitter_max_ms']:.3f} ms")


def test_ehers_graph_episode_with_the_rig_in_place_of_the_units_records_no_unit_parameters(tmp_path):
    """``ehers graph episode`` against a graph whose units' topics the rig answers (the README's HIL recipe):
    without ``--units-outside`` it stops before the episode, naming the flag (the units' parameter service
    is missing, so the result could not record what the units ran with); with it the episode runs and the
    result's parameters say who answered instead of holding unit parameters the rig never had."""
    with Graph(without=["ehers_units"], log_dir=tmp_path / "logs", one_process=True) as graph:
        rig = subprocess.Popen([sys.executable, str(ROOT / "examples" / "external_rig.py")], env=graph.environment,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            command = [sys.executable, "-m", "ehers_bringup.cli", "graph", "--wait-s", "60", "episode",
                       "--duration-s", "0.3", "--warmup-s", "2.2", "--seed", "3"]
            refused = subprocess.run([*command, "--json", str(tmp_path / "refused.json")], env=graph.environment,
                                     capture_output=True, text=True, timeout=600)
            ran = subprocess.run([*command, "--units-outside", "--json", str(tmp_path / "hil.json")],
                                 env=graph.environment, capture_output=True, text=True, timeout=600)
        finally:
            end_process(rig, timeout_s=10.0)
    assert refused.returncode == 1, refused.stderr
    assert "/ehers_units/get_parameters" in refused.stderr and "--units-outside" in refused.stderr
    assert not (tmp_path / "refused.json").exists()
    assert ran.returncode == 0, ran.stderr
    result = json.loads((tmp_path / "hil.json").read_text())
    assert result["state"] == "finished" and result["steps"] == EpisodeConditions(duration_s=0.3, warmup_s=2.2).total_steps
    assert math.isfinite(result["a_v"]) and result["ENG"] > 0.0  # the rig's currents
    parameters = result["parameters"]
    assert "ehers" not in parameters and "ehers_units" in parameters["outside"]
    assert parameters["conditions"]["seed"] == 3 and parameters["conditions"]["duration_s"] == 0.3
    assert "tyre" in parameters["bus"]
