"""A fault-injecting outside rig for the graph's fault tests (tests/test_graph_faults.py), run as a process.

``--role rig`` (graph started ``--without road_profile ehers_units``): answers ``/clock`` with a sine road
(the same under every wheel, rate = the exact segment difference) and
``/bus_dynamics/stroke`` with an ideal damper F = c v and its generator (as examples/external_rig.py), and
spoils one value per planned episode. ``--role intruder`` (full graph): sends only the planned bad messages
(a load-resistance command, a second damper force for a step) next to the real nodes.

``--plan`` JSON: {episode id: {"kind": ..., "step": k, "corner": i, "value": x}}; kinds: force, current,
resistance, road, steer, stamp (the damper force stamped 1 ns off), rollover (a roll moment from step k on,
within the force bound), command (a load-resistance command), duplicate (a second damper force).
The episode id comes from ``/episode``; an episode not in the plan is answered cleanly. A fault is sent once,
at the first step >= its step the process sees (the rig sees every step: exactly at it; the intruder only the
newest request each time it looks).
"""
from __future__ import annotations

import argparse
import json
import math

import rclpy
from rclpy.duration import Duration
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from ehers_interfaces import topics
from ehers_interfaces import wire

DAMPING_NS_PER_M = 3000.0
RESISTANCE_OHM = 15.0
EFFICIENCY = 0.5
CORNERS = ["LF", "LR", "RF", "RR"]
ROAD_AMPLITUDE_M, ROAD_FREQUENCY_HZ = 0.01, 1.5


def elevation(time_ns: int) -> float:
    return ROAD_AMPLITUDE_M * math.sin(2.0 * math.pi * ROAD_FREQUENCY_HZ * time_ns * 1e-9)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--role", choices=("rig", "intruder"), required=True)
    parser.add_argument("--plan", required=True)
    parser.add_argument("--ready-command", type=float, default=None,
                        help="print 'ready' once every command reader acknowledged this load resistance (ohm)")
    options, ros_arguments = parser.parse_known_args()
    plan = {str(key): value for key, value in json.loads(options.plan).items()}
    rclpy.init(args=["fault_rig", *ros_arguments])
    # no parameter services, the step topics taken as CDR bytes (ehers_interfaces.wire): the intruder keeps up with
    # the graph (it sees every request; with rclpy messages it fell behind the episode on a loaded machine)
    node = rclpy.create_node(f"fault_{options.role}", start_parameter_services=False)
    strokes = wire.JointStateReader()
    qos = topics.topic_qos
    force = node.create_publisher(JointState, topics.DAMPER_FORCE, qos(topics.DAMPER_FORCE))
    steer = node.create_publisher(Float64, topics.STEER_COMMAND, qos(topics.STEER_COMMAND))
    command = node.create_publisher(Float64MultiArray, topics.LOAD_RESISTANCE_COMMAND, qos(topics.LOAD_RESISTANCE_COMMAND))
    rig = options.role == "rig"
    if rig:
        road = node.create_publisher(JointState, topics.ROAD, qos(topics.ROAD))
        generator = node.create_publisher(JointState, topics.GENERATOR, qos(topics.GENERATOR))
    episode = {"id": None, "step_ns": 1}

    sent: set[tuple[str, str]] = set()

    def fault(kind: str, k: int):
        """The planned fault of this kind at step k: once, at the first step >= its step seen (an intruder's
        subscription may be matched late and miss steps); a roll moment at every step from it on."""
        planned = plan.get(episode["id"])
        if planned is None or planned["kind"] != kind or k < planned["step"]:
            return None
        if kind != "rollover":
            if (episode["id"], kind) in sent:
                return None
            sent.add((episode["id"], kind))
        return planned

    def on_episode(message) -> None:
        episode["id"] = message.message
        episode["step_ns"] = int(topics.values_dict(message.values)["step_ns"])

    def on_clock(data: bytes) -> None:
        time_ns = wire.stamp_ns(data)
        k = time_ns // episode["step_ns"]
        if rig:
            q = elevation(time_ns)
            positions = [q] * 4
            rate = (elevation(time_ns + episode["step_ns"]) - q) / (episode["step_ns"] * 1e-9)
            if (planned := fault("road", k)) is not None:
                positions[planned["corner"]] = planned["value"]
            out = JointState(name=CORNERS, position=positions, velocity=[rate] * 4)
            topics.set_stamp(out.header.stamp, time_ns)
            road.publish(out)
        if (planned := fault("command", k)) is not None:
            command.publish(Float64MultiArray(data=[planned["value"]]))

    def on_stroke(data: bytes) -> None:
        message = strokes.decode(data)
        time_ns = message.stamp_ns
        k = time_ns // episode["step_ns"]
        header = JointState().header
        topics.set_stamp(header.stamp, time_ns)
        if (planned := fault("steer", k)) is not None:
            steer.publish(Float64(data=planned["value"]))
        if (planned := fault("duplicate", k)) is not None:
            out = JointState(header=header, name=CORNERS, effort=[planned["value"]] * 4)
            force.publish(out)
        if not rig:
            return
        rates = message.velocity.tolist()
        forces = [DAMPING_NS_PER_M * rate for rate in rates]
        currents = [(EFFICIENCY * DAMPING_NS_PER_M * rate * rate / RESISTANCE_OHM) ** 0.5 for rate in rates]
        resistances = [RESISTANCE_OHM] * 4
        stamp_ns = time_ns
        if (planned := fault("force", k)) is not None:
            forces[planned["corner"]] = planned["value"]
        if (planned := fault("rollover", k)) is not None:
            forces = [planned["value"], planned["value"], -planned["value"], -planned["value"]]
        if (planned := fault("current", k)) is not None:
            currents[planned["corner"]] = planned["value"]
        if (planned := fault("resistance", k)) is not None:
            resistances[planned["corner"]] = planned["value"]
        if fault("stamp", k) is not None:
            stamp_ns += 1
        out = JointState(name=list(message.name), effort=forces)
        topics.set_stamp(out.header.stamp, stamp_ns)
        force.publish(out)
        gen = JointState(header=header, name=list(message.name), position=currents,
                         velocity=[current * RESISTANCE_OHM for current in currents], effort=resistances)
        generator.publish(gen)

    node.create_subscription(DiagnosticStatus, topics.EPISODE, on_episode, qos(topics.EPISODE))
    # the rig answers every request; the intruder keeps only the newest (keep last 1): it acts at the first step
    # >= the planned one it sees even when it runs behind the graph (a graph faster than its executor ended an
    # episode before the intruder had worked through the requests queued for it, and the fault came too late)
    requests = qos(topics.CLOCK) if rig else QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                                        durability=DurabilityPolicy.VOLATILE)
    node.create_subscription(Clock, topics.CLOCK, on_clock, requests, raw=True)
    node.create_subscription(JointState, topics.STROKE, on_stroke, requests, raw=True)

    def report_ready() -> None:
        # matched on this side is not yet matched on the units' side (a reader that has not discovered this
        # writer drops its samples): a harmless command (the episode's own resistance; the units reset it at
        # each episode start) is sent until every command reader has acknowledged it
        readers = node.get_subscriptions_info_by_topic(topics.LOAD_RESISTANCE_COMMAND)
        if (command.get_subscription_count() >= len(readers) > 0
                and any(reader.node_name == topics.UNITS_NODE for reader in readers)):
            command.publish(Float64MultiArray(data=[options.ready_command] * 4))
            if command.wait_for_all_acked(Duration(seconds=1.0)):
                print("ready", flush=True)
                node.destroy_timer(ready_timer)

    if options.ready_command is not None:
        ready_timer = node.create_timer(0.05, report_ready)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    main()
