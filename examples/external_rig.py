#!/usr/bin/env python3
"""A stand-in for the ``ehers_units`` node: what a hardware rig (or anyone's damper model) must do.

Standalone: imports rclpy and the standard library only (and joint_state_cdr.py beside it), nothing of EHERS
Bench. Start the graph without its units (``ehers launch --without ehers_units``), then run this in the same
ROS_DOMAIN_ID:

    ROS_DOMAIN_ID=<id> ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST python3 examples/external_rig.py

The lockstep contract: for every ``/bus_dynamics/stroke`` (sensor_msgs/JointState, names LF LR RF RR,
position = stroke m, velocity = stroke rate m/s) answer, with the SAME header.stamp,
``/ehers_units/damper_force`` (effort = force N, + pushes the body up) and ``/ehers_units/generator``
(position = current A, velocity = voltage V, effort = load resistance ohm). RELIABLE QoS, keep last 30000
(the graph's own depth, 30 s at 1 kHz: a rig that falls behind a real-time bus answers late, but every
stroke; with 1000 it lost strokes after 1 s behind and the episode ended with steps missing).
One message per step and topic, every value finite and within the documented bounds (``INPUT_BOUNDS`` in
ehers_interfaces/topics.py, e.g. |force| <= 1 MN, resistance in [1 mohm, 1 Mohm]): otherwise the episode ends
with an ERROR result naming the topic, field, corner, value and step.

This "rig" is an ideal regenerative linear damper: F = c v, and a share ``efficiency`` of the power
F v goes into the load R: I = sqrt(efficiency c v^2 / R), V = I R. Its load is programmable like the
units': ``/ehers_units/load_resistance_cmd`` (std_msgs/Float64MultiArray, 1 value for all or one per
corner, ohm; clamped to 1 mohm .. 1 Mohm) sets R from the next stroke on (``examples/semi_active_controller.py --units-node
external_rig`` drives it).

Lean at 1 kHz (each stroke crosses two processes and back within the step): messages are read and written
as their serialized bytes (joint_state_cdr.py), not converted to rclpy message objects, and the loop waits on
its two subscriptions with one rclpy wait set (as ``rclpy.wait_for_message`` does) and takes what came,
instead of ``rclpy.spin``, whose executor rebuilds its wait set from every entity of the node on each wake
(tens to a hundred microseconds). ``--priority N`` runs the rig under SCHED_FIFO priority N (Linux, needs
the right to: root or CAP_SYS_NICE): on a busy machine the scheduler then never makes a stroke wait for
another program.
"""
import argparse
import math
import os

import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation  # rclpy's wait set
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerGuardCondition
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from joint_state_cdr import joint_state_bytes, read_float64_array, read_joint_state

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=30000, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)
#: The load a command may set, ohm (the generator's documented bounds: 1 mohm .. 1 Mohm).
MIN_LOAD_OHM, MAX_LOAD_OHM = 1e-3, 1e6


def commanded_load(data: bytes, load: tuple) -> tuple:
    """The load after a command (Float64MultiArray bytes): 1 value for all corners or one per corner, clamped
    as the units clamp; anything else leaves ``load`` as it was."""
    values = read_float64_array(data)
    if len(values) in (1, 4) and all(math.isfinite(value) for value in values):
        return tuple(min(max(value, MIN_LOAD_OHM), MAX_LOAD_OHM) for value in values)
    return load


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--damping", type=float, default=3000.0, help="c, N s/m (default 3000)")
    parser.add_argument("--efficiency", type=float, default=0.5, help="share of F v into the load (default 0.5)")
    parser.add_argument("--resistance", type=float, default=15.0, help="load R until commanded, ohm (default 15)")
    parser.add_argument("--priority", type=int, default=0, help="SCHED_FIFO priority 1..99 (default 0: normal)")
    options, ros_arguments = parser.parse_known_args()
    if options.priority:  # before rclpy: the DDS threads it starts inherit the policy
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(options.priority))
    rclpy.init(args=["external_rig", *ros_arguments])
    node = rclpy.create_node("external_rig", start_parameter_services=False)
    force_publisher = node.create_publisher(JointState, "/ehers_units/damper_force", QOS)
    generator_publisher = node.create_publisher(JointState, "/ehers_units/generator", QOS)
    # taken by the loop below, not by an executor: the callbacks are never called
    strokes = node.create_subscription(JointState, "/bus_dynamics/stroke", lambda _: None, QOS, raw=True)
    commands = node.create_subscription(Float64MultiArray, "/ehers_units/load_resistance_cmd", lambda _: None,
                                        QOS, raw=True)
    load = (options.resistance,)  # one value for all corners, or one per corner

    def answer(data: bytes) -> None:
        head, names, _, rates, _ = read_joint_state(data)
        resistances = [load[index % len(load)] for index in range(len(rates))]  # corners LF, LR, RF, RR in turn
        forces = [options.damping * rate for rate in rates]
        currents = [math.sqrt(options.efficiency * options.damping * rate * rate / resistance)
                    for rate, resistance in zip(rates, resistances)]
        force_publisher.publish(joint_state_bytes(head, effort=forces))  # the bus waits for this one first
        generator_publisher.publish(joint_state_bytes(
            head, position=currents, velocity=[current * resistance for current, resistance in zip(currents, resistances)],
            effort=resistances))

    wait_set = rclpy_implementation.WaitSet(2, 1, 0, 0, 0, 0, node.context.handle)
    interrupted = SignalHandlerGuardCondition(context=node.context)  # Ctrl-C / SIGTERM wakes the wait
    try:
        while node.context.ok():
            # everything that came: the commands first (they apply from the next stroke on), then each stroke
            while (taken := commands.handle.take_message(Float64MultiArray, True)) is not None:
                load = commanded_load(taken[0], load)
            while (taken := strokes.handle.take_message(JointState, True)) is not None:
                answer(taken[0])
            wait_set.clear_entities()
            wait_set.add_subscription(strokes.handle)
            wait_set.add_subscription(commands.handle)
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
