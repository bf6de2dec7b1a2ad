"""Step rate, CPU per step and real-time lateness of the ROS 2 graph, before and after a change, interleaved.

    .venv/bin/python bench/graph_rate.py --output bench/results/graph_rate.json [--before 3262c41] [--rounds 2]
        [--duration-s 20] [--with-engine] [--breakdown]

The tree at ``--before`` (a commit of this repository, extracted with ``git archive`` into a temporary folder)
and this tree run the same measurements alternately, ``--rounds`` times each (before, after, before, after,
...), each round in a fresh process whose PYTHONPATH is that tree (its nodes, its examples); so both see the
same machine load, which is recorded (``os.getloadavg``) before and after each run. Per tree and round:

- lockstep at 1 kHz, the four nodes (road_profile, bus_dynamics, ehers_units, metrics; no recorder);
- real-time mode at 1 kHz, the four nodes;
- real-time mode at 1 kHz with ``examples/external_rig.py`` in place of ehers_units and
  ``examples/semi_active_controller.py`` commanding the load resistance (the HIL case);
- the same with ``--priority N`` (default 20): the bus's ``realtime_priority`` and the examples' ``--priority``,
  SCHED_FIFO for the graph's process and the two examples (a tree without them: recorded as not supported).

Each run is a ``--duration-s`` scored episode (+ 2 s warm-up) after a short unmeasured one (the nodes'
compiled kernels loaded). Reported: steps per second and real-time factor of the stepping loop
(bus_dynamics' clock, handshake excluded), late steps (and their share of the steps) and step-start jitter
(p99, max, mean) in real time, and the CPU time each process used per step (user + system, all its threads,
DDS included, from /proc). ``--graph-in-one-process`` runs both trees' graphs with their nodes in one process
(``Graph(one_process=True)``; the rig and the controller are their own processes anyway).
``--before none`` measures this tree alone. ``--with-engine`` adds the in-process engine at 1 kHz,
``--breakdown`` the per-step pieces timed in one process (:func:`step_breakdown`), ``--floor`` the DDS cost
of one message between two processes and between two nodes of one process (:func:`dds_floor`).

``--one-process`` compares, instead of two trees, this tree's graph with its four nodes in four processes
("before") and in one process ("after", ``Graph(one_process=True)``: ehers_bringup.one_process), the same
runs alternately, round after round.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("steps", "steps_per_s", "real_time_factor", "wall_time_s", "late_steps", "jitter_p99_s", "jitter_max_s",
        "jitter_mean_s", "realtime_priority", "a_v", "ENG")
#: The runs of one round: (label, mode, step s, with the external rig and the controller, SCHED_FIFO).
RUNS = (("lockstep 1 kHz", "lockstep", 1e-3, False, False), ("real time 1 kHz", "realtime", 1e-3, False, False),
        ("real time 1 kHz, external rig + controller", "realtime", 1e-3, True, False),
        ("real time 1 kHz, external rig + controller, SCHED_FIFO", "realtime", 1e-3, True, True))


def process_cpu_s(pid: int) -> float:
    """User + system CPU time of a process (all threads), s (Linux /proc/<pid>/stat fields 14 and 15)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# ------------------------------------------------------------------------------ one tree, one round
def _measure(graph, conditions, mode: str, ehers, outside: dict[str, int], bus: dict) -> dict:
    processes = {node.name: node.process.pid for node in graph.launcher.processes} | outside
    # unmeasured, in lockstep with a long step timeout: a fresh tree's nodes compile their kernels on the first
    # step (tens of seconds on a loaded machine); then the measured one with the packaged timeout
    graph.run_episode(conditions.__class__(duration_s=1.2, warmup_s=1.0, step_s=conditions.step_s, seed=2),
                      ehers=ehers, bus={"step_timeout_s": 600.0})
    cpu_before = {name: process_cpu_s(pid) for name, pid in processes.items()}
    load_before = os.getloadavg()[0]
    started = time.perf_counter()
    result = graph.run_episode(conditions, ehers=ehers, mode=mode, bus={"step_timeout_s": 5.0, **bus})
    wall = time.perf_counter() - started
    cpu_us = {name: (process_cpu_s(pid) - cpu_before[name]) / conditions.total_steps * 1e6
              for name, pid in processes.items()}
    late = {"late_share": result["late_steps"] / result["steps"]} if "late_steps" in result and result.get("steps") else {}
    return {"episode_wall_s": wall, **{key: result[key] for key in KEYS if key in result}, **late,
            "cpu_us_per_step": {**cpu_us, "all": sum(cpu_us.values())},
            "load_average_1min": [load_before, os.getloadavg()[0]]}


def run_round(duration_s: float, one_process: bool = False, priority: int = 20) -> list[dict]:
    """The :data:`RUNS` on the tree this process imports (its PYTHONPATH), one graph per configuration
    (``one_process``: the graph's nodes in one process; ``priority``: the SCHED_FIFO priority of the last run)."""
    from ehers_interfaces.conditions import EpisodeConditions
    from ehers_bringup.graph import Graph
    from ehers_bringup.launch import wait_for_line
    from ehers_suspension.parameter_file import load_ehers_parameters

    ehers = load_ehers_parameters()
    tree = Path(sys.modules["ehers_bringup"].__file__).resolve().parents[1]
    rows = []
    supports_priority = ("realtime_priority" in (tree / "ehers_vehicle" / "node.py").read_text()
                         and "--priority" in (tree / "examples" / "external_rig.py").read_text())
    for label, mode, step_s, with_rig, fifo in RUNS:
        if fifo and not supports_priority:
            rows.append({"run": label, "mode": mode, "rate_hz": round(1.0 / step_s),
                         "error": "not supported by this tree (no realtime_priority / --priority)"})
            continue
        conditions = EpisodeConditions(duration_s=duration_s, warmup_s=2.0, step_s=step_s, seed=1)
        with Graph(without=["ehers_units"] if with_rig else (), **({"one_process": True} if one_process else {})) as graph:
            outside: dict[str, subprocess.Popen] = {}
            try:
                if with_rig:  # a rig that takes the load commands (this tree's) has the controller in the loop
                    rig = tree / "examples" / "external_rig.py"
                    commanded = "load_resistance_cmd" in rig.read_text()
                    scheduling = ["--priority", str(priority)] if fifo else []
                    for path, arguments in ((rig, []), (tree / "examples" / "semi_active_controller.py",
                                                       ["--units-node", "external_rig"] if commanded else [])):
                        outside[path.stem] = subprocess.Popen(
                            [sys.executable, str(path), *arguments, *scheduling], env=graph.environment, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, start_new_session=True)
                    if commanded:
                        wait_for_line(outside["semi_active_controller"], "connected", 120.0)
                    else:  # the rig ignores the commands: the controller is only load; let it match
                        time.sleep(5.0)
                row = _measure(graph, conditions, mode, None if with_rig else ehers,  # the rig: no units node
                               {name: p.pid for name, p in outside.items()},
                               {"realtime_priority": priority} if fifo else {})
            except Exception as error:  # noqa: BLE001 - one failed run (a loaded machine) is recorded, not fatal
                row = {"error": f"{type(error).__name__}: {error}"}
            finally:
                for process in outside.values():
                    process.terminate()
                    process.wait(timeout=20)
        rows.append({"run": label, "mode": mode, "rate_hz": round(1.0 / step_s), **row})
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    return rows


# ------------------------------------------------------------------------------------ interleaving
def extract_tree(commit: str, folder: Path) -> Path:
    """The files of ``commit`` (this repository) in ``folder`` (``git archive``: no checkout is touched)."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    return folder


def run_tree(tree: Path, duration_s: float, one_process: bool = False, priority: int = 20) -> list[dict]:
    environment = {**os.environ, "PYTHONPATH": str(tree)}
    completed = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--round", "--duration-s",
                                str(duration_s), "--priority", str(priority),
                                *(["--one-process"] if one_process else [])],
                               env=environment, cwd=tree, stdout=subprocess.PIPE, text=True)
    if completed.returncode:
        raise RuntimeError(f"the round on {tree} failed (exit {completed.returncode})")
    return json.loads(completed.stdout)


def pairs_table(rounds: list[dict]) -> list[dict]:
    """Per run and round: before / after side by side, their ratio and the load of both."""
    table = []
    for round_ in rounds:
        for before, after in zip(round_["before"], round_["after"]):
            if "error" in after:
                table.append({"run": after["run"], "round": round_["round"],
                              "error": [before.get("error"), after.get("error")]})
                continue
            if "error" in before:  # (e.g. a run the old tree cannot do): the new figures alone
                table.append({"run": after["run"], "round": round_["round"], "error": [before["error"], None],
                              **{key: [None, after.get(key)] for key in ("steps_per_s", "late_steps", "late_share",
                                                                        "jitter_p99_s", "jitter_max_s")},
                              "cpu_us_per_step": [None, after["cpu_us_per_step"]],
                              "load_average_1min": [None, after["load_average_1min"]]})
                continue
            table.append({
                "run": after["run"], "round": round_["round"],
                "steps_per_s": [before["steps_per_s"], after["steps_per_s"]],
                "steps_per_s_ratio": after["steps_per_s"] / before["steps_per_s"],
                "cpu_us_per_step_all": [before["cpu_us_per_step"]["all"], after["cpu_us_per_step"]["all"]],
                "cpu_ratio_before_over_after": before["cpu_us_per_step"]["all"] / after["cpu_us_per_step"]["all"],
                "late_steps": [before.get("late_steps"), after.get("late_steps")],
                "late_share": [before.get("late_share"), after.get("late_share")],
                "jitter_p99_s": [before.get("jitter_p99_s"), after.get("jitter_p99_s")],
                "cpu_us_per_step": [before["cpu_us_per_step"], after["cpu_us_per_step"]],
                "load_average_1min": [before["load_average_1min"], after["load_average_1min"]]})
    return table


def ping_pong(role: str, count: int) -> dict[str, float]:
    """One side of :func:`dds_floor`: ``a`` sends a Clock's CDR bytes on /ping and waits for /pong; ``b`` answers;
    ``one``: both, as two nodes of one process (one Context), in turn on one thread."""
    if role == "one":
        return _ping_pong_one_process(count)
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rosgraph_msgs.msg import Clock

    from ehers_interfaces import topics
    from ehers_interfaces import wire

    rclpy.init(args=[])
    node = rclpy.create_node(f"ping_pong_{role}", start_parameter_services=False)
    outgoing, incoming = ("/ping", "/pong") if role == "a" else ("/pong", "/ping")
    publisher = node.create_publisher(Clock, outgoing, topics.topic_qos(topics.CLOCK))
    subscription = node.create_subscription(Clock, incoming, lambda data: None, topics.topic_qos(topics.CLOCK), raw=True)
    wait_set = rclpy_implementation.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
    while publisher.get_subscription_count() < 1 or subscription.get_publisher_count() < 1:
        time.sleep(0.01)
    time.sleep(1.0)  # the other side's match too
    writer = wire.ClockWriter()

    def take() -> bytes:
        while (taken := subscription.handle.take_message(Clock, True)) is None:
            wait_set.clear_entities()
            wait_set.add_subscription(subscription.handle)
            wait_set.wait(int(5e9))
        return taken[0]

    publish_s = 0.0
    started, cpu = time.perf_counter(), time.process_time()
    for k in range(count):
        if role == "a":
            before = time.thread_time()
            publisher.publish(writer.encode(k))
            publish_s += time.thread_time() - before
            take()
        else:
            publisher.publish(writer.encode(wire.stamp_ns(take())))
    figures = {"round_trips_per_s": count / (time.perf_counter() - started),
               "cpu_us_per_round_trip": (time.process_time() - cpu) / count * 1e6}
    if role == "a":
        figures["publish_us_writer_thread"] = publish_s / count * 1e6
    time.sleep(0.5)
    node.destroy_node()
    rclpy.shutdown()
    return figures


def _ping_pong_one_process(count: int) -> dict[str, float]:
    """:func:`ping_pong` between two nodes of one process: Fast DDS delivers inside ``publish`` (intra-process
    delivery), so each take finds its message at once (counted: ``takes_that_waited``)."""
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rosgraph_msgs.msg import Clock

    from ehers_interfaces import topics, wire

    rclpy.init(args=[])
    qos = topics.topic_qos(topics.CLOCK)
    sides = []
    for role, outgoing, incoming in (("a", "/ping", "/pong"), ("b", "/pong", "/ping")):
        node = rclpy.create_node(f"ping_pong_one_{role}", start_parameter_services=False)
        sides.append((node, node.create_publisher(Clock, outgoing, qos),
                      node.create_subscription(Clock, incoming, lambda data: None, qos, raw=True)))
    while any(p.get_subscription_count() < 1 or s.get_publisher_count() < 1 for _, p, s in sides):
        time.sleep(0.01)
    time.sleep(1.0)
    wait_set = rclpy_implementation.WaitSet(1, 0, 0, 0, 0, 0, sides[0][0].context.handle)
    waited = [0]

    def take(subscription) -> bytes:
        while (taken := subscription.handle.take_message(Clock, True)) is None:
            waited[0] += 1
            wait_set.clear_entities()
            wait_set.add_subscription(subscription.handle)
            wait_set.wait(int(5e9))
        return taken[0]

    writer = wire.ClockWriter()
    (_, publish_a, take_a), (_, publish_b, take_b) = sides
    started, cpu = time.perf_counter(), time.process_time()
    for k in range(count):
        publish_a.publish(writer.encode(k))
        publish_b.publish(writer.encode(wire.stamp_ns(take(take_b))))
        take(take_a)
    figures = {"round_trips_per_s": count / (time.perf_counter() - started),
               "cpu_us_per_round_trip": (time.process_time() - cpu) / count * 1e6, "takes_that_waited": waited[0]}
    for node, _, _ in sides:
        node.destroy_node()
    rclpy.shutdown()
    return figures


def dds_floor(count: int = 5000) -> dict[str, dict[str, float]]:
    """The DDS cost of one message, apart from the graph: two processes bounce a 12-byte Clock as CDR bytes
    (this tree's QoS and Fast DDS profile, a leased domain). Each side's CPU per round trip is one publish
    and one take with their wake-up: about what one step topic costs its two ends. ``one_process``: the
    same two sides as two nodes of one process, in turn on one thread (CPU of both per round trip)."""
    from ehers_bringup import launch

    lease = launch.DomainLease()
    try:
        with tempfile.TemporaryDirectory(prefix="graph_rate_floor_") as folder:
            (Path(folder) / launch.FASTDDS_PROFILE_NAME).write_text(launch.FASTDDS_PROFILE)
            environment = launch.graph_environment(lease.domain_id, Path(folder))
            sides = {role: subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--ping-pong", role,
                                             str(count)], env=environment, stdout=subprocess.PIPE, text=True)
                     for role in ("b", "a")}
            figures = {role: json.loads(process.communicate(timeout=600)[0]) for role, process in sides.items()}
            one = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--ping-pong", "one", str(count)],
                                 env=environment, stdout=subprocess.PIPE, text=True, timeout=600, check=True)
            return {**figures, "one_process": json.loads(one.stdout)}
    finally:
        lease.release()


def step_breakdown() -> dict[str, float]:
    """In one process, us a call: the model steps at batch 1, and a stroke / IMU message made as an rclpy
    message (new, and filled again) against its CDR bytes written by ehers_interfaces.wire."""
    import numpy as np

    from ehers_interfaces import topics
    from ehers_interfaces import wire
    from ehers_interfaces.conditions import EpisodeConditions
    from ehers_metrics import episode_scorer
    from ehers_suspension.parameter_file import load_ehers_parameters
    from ehers_suspension.unit import EhersUnits
    from ehers_vehicle.bus import BusModel
    from ehers_vehicle.parameters import load_bus_parameters

    def per_call_us(function, calls: int = 2000) -> float:
        function()
        started = time.perf_counter()
        for _ in range(calls):
            function()
        return (time.perf_counter() - started) / calls * 1e6

    bus = BusModel(load_bus_parameters(), batch=1)
    state = bus.initial_state(70 / 3.6)
    zeros, steer = np.zeros((1, 4)), np.zeros(1)
    units = EhersUnits(load_ehers_parameters(), shape=(1, 4))
    unit_state, rate = units.initial_state(), np.full((1, 4), 0.01)
    scorer = episode_scorer.EpisodeScorer(EpisodeConditions(duration_s=20.0, warmup_s=2.0, step_s=1e-3), 9.81)
    gravity = np.array([[0.0, 0.0, 9.81]])

    def add_step() -> None:
        if not scorer.finished:
            scorer.add_step(gravity, zeros, zeros + 10.0, zeros + 3e4)

    values = np.arange(4.0)
    reused = {"stroke": None, "imu": None}

    def stroke_reused() -> None:
        reused["stroke"] = topics.corner_joint_state(1, position=values, velocity=values, message=reused["stroke"])

    def imu_reused() -> None:
        reused["imu"] = topics.imu_message(1, values[:3], values[:3], 0.1, 0.2, 0.3, message=reused["imu"])

    stroke_writer = wire.JointStateWriter(topics.CORNERS, ("position", "velocity"))
    imu_writer = wire.ImuWriter("passenger_point")
    stroke_bytes = stroke_writer.encode(1, values, values)
    reader = wire.JointStateReader()
    return {
        "bus_model_advance_batch1": per_call_us(lambda: bus.advance(state, zeros, zeros, zeros, steer, 1e-3)),
        "units_step_batch1": per_call_us(lambda: units.step(unit_state, zeros, rate, 1e-3)),
        "scorer_add_step": per_call_us(add_step, 20000),
        "stroke_message_new": per_call_us(lambda: topics.corner_joint_state(1, position=values, velocity=values)),
        "stroke_message_reused": per_call_us(stroke_reused),
        "stroke_cdr_wire": per_call_us(lambda: stroke_writer.encode(1, position=values, velocity=values), 20000),
        "stroke_cdr_read_wire": per_call_us(lambda: reader.decode(stroke_bytes), 20000),
        "imu_message_new": per_call_us(lambda: topics.imu_message(1, values[:3], values[:3], 0.1, 0.2, 0.3)),
        "imu_message_reused": per_call_us(imu_reused),
        "imu_cdr_wire": per_call_us(lambda: imu_writer.encode(1, topics.quaternion_from_euler(0.1, 0.2, 0.3),
                                                              values[:3], values[:3]), 20000),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", default="bench/results/graph_rate.json")
    parser.add_argument("--before", default="3262c41", help="commit to compare with ('none': this tree alone)")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--duration-s", type=float, default=20.0)
    parser.add_argument("--with-engine", action="store_true")
    parser.add_argument("--breakdown", action="store_true", help="also the per-step pieces in one process (us a call)")
    parser.add_argument("--floor", action="store_true", help="also the DDS cost of one message (dds_floor)")
    parser.add_argument("--one-process", action="store_true",
                        help="compare this tree's graph in four processes (before) and in one (after) instead of two trees")
    parser.add_argument("--graph-in-one-process", action="store_true",
                        help="run both trees' graphs with their nodes in one process (Graph(one_process=True))")
    parser.add_argument("--priority", type=int, default=20,
                        help="SCHED_FIFO priority of the last run (bus realtime_priority, the examples' --priority)")
    parser.add_argument("--round", action="store_true", help=argparse.SUPPRESS)  # one round on this PYTHONPATH
    parser.add_argument("--ping-pong", nargs=2, help=argparse.SUPPRESS)  # one side of dds_floor: ROLE COUNT
    options = parser.parse_args()
    if options.round:
        print(json.dumps(run_round(options.duration_s, options.one_process, options.priority)))
        return
    if options.ping_pong:
        print(json.dumps(ping_pong(options.ping_pong[0], int(options.ping_pong[1]))))
        return
    from ehers_common.atomic_output import write_json_atomic

    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    document = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
                "before": f"{head}, four processes" if options.one_process else options.before,
                "after": f"{head}, one process" if options.one_process else head,
                "graph_in_one_process": options.one_process or options.graph_in_one_process,
                "scored_duration_s": options.duration_s, "warmup_s": 2.0, "rounds": []}
    with tempfile.TemporaryDirectory(prefix="graph_rate_before_") as folder:
        before = None if options.before == "none" or options.one_process else extract_tree(options.before, Path(folder))
        for index in range(options.rounds):
            round_ = {"round": index}
            if options.one_process:
                for name, one_process in (("before", False), ("after", True)):
                    print(f"round {index}: {name} ({'one process' if one_process else 'four processes'})",
                          file=sys.stderr, flush=True)
                    round_[name] = run_tree(ROOT, options.duration_s, one_process)
            for name, tree in () if options.one_process else (("before", before), ("after", ROOT)):
                if tree is not None:
                    print(f"round {index}: {name} ({tree})", file=sys.stderr, flush=True)
                    round_[name] = run_tree(tree, options.duration_s, options.graph_in_one_process, options.priority)
            document["rounds"].append(round_)
    if before is not None or options.one_process:
        document["pairs"] = pairs_table(document["rounds"])
        for row in document["pairs"]:
            print(json.dumps(row), flush=True)
    if options.with_engine:
        from ehers_interfaces.conditions import EpisodeConditions
        from ehers_cosim.engine import run_episode
        from ehers_suspension.parameter_file import load_ehers_parameters
        from ehers_vehicle.parameters import load_bus_parameters

        conditions = EpisodeConditions(duration_s=options.duration_s, warmup_s=2.0, step_s=1e-3, seed=1)
        result = run_episode(conditions, load_ehers_parameters(), load_bus_parameters())
        steps = conditions.total_steps
        document["in_process_1khz"] = {"steps_per_s": steps / result.wall_time_s,
                                       "real_time_factor": steps * 1e-3 / result.wall_time_s,
                                       "wall_time_s": result.wall_time_s, **result.member(0)}
        print(document["in_process_1khz"], flush=True)
    if options.floor:
        document["dds_floor"] = {**dds_floor(), "load_average_1min": os.getloadavg()[0]}
        print(document["dds_floor"], flush=True)
    if options.breakdown:
        document["step_breakdown_us"] = step_breakdown()
        print(document["step_breakdown_us"], flush=True)
    write_json_atomic(options.output, document)
    print(f"wrote {options.output}")


if __name__ == "__main__":
    main()
