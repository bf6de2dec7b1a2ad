#!/usr/bin/env python3
"""A simple semi-active controller: switches each EHERS unit's electrical load from the stroke rates.

Standalone: imports rclpy and the standard library only (and joint_state_cdr.py beside it), nothing of EHERS
Bench. Run it beside a graph (same ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST):

    python3 examples/semi_active_controller.py --low 5 --high 60 --threshold 0.05

A regenerative damper damps harder at a LOW load resistance (more current, more generator torque). This
controller damps hard on fast strokes and softly on slow ones (a crude "groundhook-free" rule, enough to
prove the interface): for each corner, R = low when |stroke rate| > threshold, else high.
It subscribes ``/bus_dynamics/stroke`` (sensor_msgs/JointState: velocity = stroke rate m/s, names LF LR RF
RR) and publishes ``/ehers_units/load_resistance_cmd`` (std_msgs/Float64MultiArray: 4 values in ohm,
corner order LF LR RF RR; the units clamp them to their safe range). Commands are not part of the
lockstep: they apply from the next step the units receive after them. Once it is matched to a stroke
publisher and to every command subscriber it knows of, the units node among them (``--units-node``;
``external_rig`` for examples/external_rig.py), and each of those has acknowledged a first command (the
soft setting, ``--high`` on every corner), it prints ``connected`` on stdout: start episodes after
that line, or their first steps may run uncontrolled (a controller that has just joined can take seconds
to discover the units on a loaded machine).

Lean at 1 kHz: messages are read and written as their serialized bytes (joint_state_cdr.py), not converted
to rclpy message objects; the loop waits on the stroke subscription with one rclpy wait set (as
``rclpy.wait_for_message`` does) instead of ``rclpy.spin`` (whose executor rebuilds its wait set from every
entity of the node on each wake), and it decides every ``--period-ms`` (default 5 ms, 200 Hz: well above
the bus's body and wheel modes, 1-15 Hz) on the latest stroke, the ones in between taken and dropped. A
command is sent when it changes, and again at each episode's first stroke (stamp 0: the units reset the
load at each episode start). ``--priority N`` runs it under SCHED_FIFO priority N (Linux, needs the right
to: root or CAP_SYS_NICE).
"""
import argparse
import os
import struct
import time

import rclpy
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation  # rclpy's wait set
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerGuardCondition
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from joint_state_cdr import float64_array_bytes, read_joint_state

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)
CORNERS = ("LF", "LR", "RF", "RR")
COMMAND_TOPIC = "/ehers_units/load_resistance_cmd"


def stamp_is_zero(data: bytes) -> bool:
    """Whether JointState bytes are stamped t = 0, an episode's first step (header.stamp: int32 sec, uint32
    nanosec, right after the 4-byte CDR header)."""
    return struct.unpack_from("<iI", data, 4) == (0, 0)


def connect(node, subscription, publisher, options) -> bool:
    """True once matched to a stroke publisher and to every command subscriber the graph shows, the units
    node among them, and each of those has acknowledged the soft setting (high on every corner); False if
    interrupted first."""
    while node.context.ok():
        readers = node.get_subscriptions_info_by_topic(COMMAND_TOPIC)
        if (subscription.get_publisher_count() > 0 and publisher.get_subscription_count() >= len(readers)
                and any(reader.node_name == options.units_node for reader in readers)):
            # matched here is not yet matched there: a reader that has not yet discovered this writer drops
            # its samples. Only a reader that knows the writer acknowledges, so the soft setting is sent
            # until every one has.
            publisher.publish(float64_array_bytes([options.high] * len(CORNERS)))
            if publisher.wait_for_all_acked(Duration(seconds=1.0)):
                return True
        time.sleep(0.05)
    return False


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--low", type=float, default=5.0, help="load resistance on fast strokes, ohm")
    parser.add_argument("--high", type=float, default=60.0, help="load resistance on slow strokes, ohm")
    parser.add_argument("--threshold", type=float, default=0.05, help="stroke-rate threshold, m/s")
    parser.add_argument("--units-node", default="ehers_units", help="the node that applies the commands")
    parser.add_argument("--period-ms", type=float, default=5.0,
                        help="decide at most this often, ms (default 5; 0: on every stroke)")
    parser.add_argument("--priority", type=int, default=0, help="SCHED_FIFO priority 1..99 (default 0: normal)")
    options, ros_arguments = parser.parse_known_args()
    if options.priority:  # before rclpy: the DDS threads it starts inherit the policy
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(options.priority))
    rclpy.init(args=["semi_active_controller", *ros_arguments])
    node = rclpy.create_node("semi_active_controller", start_parameter_services=False)
    publisher = node.create_publisher(Float64MultiArray, COMMAND_TOPIC, QOS)
    # taken by the loop below, not by an executor: the callback is never called
    strokes = node.create_subscription(JointState, "/bus_dynamics/stroke", lambda _: None, QOS, raw=True)
    wait_set = rclpy_implementation.WaitSet(1, 1, 0, 0, 0, 0, node.context.handle)
    interrupted = SignalHandlerGuardCondition(context=node.context)  # Ctrl-C / SIGTERM wakes the wait
    try:
        if connect(node, strokes, publisher, options):
            print("connected", flush=True)
        sent = [options.high] * len(CORNERS)
        while node.context.ok():
            latest, episode_start = None, False
            while (taken := strokes.handle.take_message(JointState, True)) is not None:
                latest = taken[0]
                episode_start = episode_start or stamp_is_zero(latest)
            if latest is not None:
                _, names, _, velocity, _ = read_joint_state(latest)
                rates = dict(zip(names, velocity))
                command = [options.low if abs(rates.get(corner, 0.0)) > options.threshold else options.high
                           for corner in CORNERS]
                if command != sent or episode_start:
                    publisher.publish(float64_array_bytes(command))
                    sent = command
                if options.period_ms > 0:
                    time.sleep(options.period_ms * 1e-3)  # the strokes meanwhile queue up (depth 1000)
            wait_set.clear_entities()
            wait_set.add_subscription(strokes.handle)
            wait_set.add_guard_condition(interrupted.handle)
            wait_set.wait(1_000_000_000)  # ns; at most 1 s, then the context is checked again
    except KeyboardInterrupt:
        pass
    finally:
        interrupted.destroy()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    main()
