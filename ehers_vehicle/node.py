"""``bus_dynamics`` node: the bus, and the owner of simulation time (ehers_vehicle model, no physics here).

Lockstep (default): per communication step k it publishes ``/clock`` = t_k and the strokes stamped t_k,
waits (at most ``step_timeout_s``) for ``/road_profile/road`` and ``/ehers_units/damper_force`` stamped t_k,
then the bus's compiled step (``kernels.advance``, the call :func:`ehers_vehicle.bus.bus_exchange` makes)
gives the IMU, tyre loads and odometry at t_k (published,
stamped t_k, each while someone subscribes) and the state at t_{k+1}: exactly the in-process engine's
scheme. A missing answer ends the episode with an error naming the topic; nothing hangs.

Real time (``mode: realtime``): step k starts at wall time t_start + k dt; the inputs stamped t_k are
awaited until ``realtime_wait_fraction`` of the step has passed, then the latest ones received are used
and the step is counted late. Start lateness (jitter) statistics go into the episode status. The bus model
is run once on a throwaway model before step 0 (its kernels' first call loads them: ~0.4 s, which the
schedule would otherwise have to catch up), and ``realtime_priority`` > 0 puts every thread of the process
under SCHED_FIFO for the episode (ehers_interfaces.realtime_priority).

Episodes: ``/bus_dynamics/start_episode`` (std_srvs/Trigger) answers the new id; the conditions come from
this node's parameters at that moment. The bus announces them on ``/episode``, waits for the
acknowledgements of ``ready_nodes`` on ``/episode/ready`` and for its exchange topics to be matched, runs,
and publishes ``/bus_dynamics/episode_status``. ``/bus_dynamics/reset`` aborts a running episode.

Bad inputs end the episode with state ``failed`` and a message naming topic, field, corner, value and step
(values ``fault_*``): a road, force or steer value that is not finite or beyond ``topics.INPUT_BOUNDS``, a
malformed message, a stamp that matches no step, a second message for a step (two publishers), or a fault
another node reports on ``/episode/fault``. So does a failure of the bus model (``BusState.status`` not
ok: rollover, numerical failure): its scores would be meaningless, so no result of it is ever level OK.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time

import numpy as np

from ehers_interfaces import batch_contract, realtime_priority, wire
from ehers_interfaces.route import route_setpoint
from ehers_vehicle.speed_command import route_command
from ehers_vehicle.bus import bus_exchange
from ehers_interfaces import topics
from ehers_interfaces.conditions import EpisodeConditions
from ehers_interfaces.ros_node import (
    StepLoop,
    accept,
    bench_node_class,
    conditions_summary,
    episode_end_text,
    float_descriptor,
    main_for,
    refuse,
    typed_descriptor,
    wait_for_answerers,
    wait_for_every_publisher,
    wait_for_matches,
)
from ehers_common.validation import ParameterError, check_integer
from ehers_vehicle import kernels
from ehers_vehicle.bus import STROKE_RATES, STROKES, BusModel, BusState, _outputs_from_table, status_name
from ehers_vehicle.parameters import BusParameters
from ehers_vehicle.tyre import TyreParameters

#: Episode conditions as ROS parameters: name -> (kind, description, low, high).
CONDITION_PARAMETERS = {
    "speed_mps": ("double", "forward speed, m/s", 0.0, 60.0),
    "road_class": ("string", "ISO 8608 road class A..H", None, None),
    "duration_s": ("double", "scored duration, s", 0.0, None),
    "warmup_s": ("double", "unscored settling time before the scored window, s", 0.0, None),
    "step_s": ("double", "communication step, s", 1e-5, 0.01),
    "seed": ("integer", "road seed (>= 0)", None, None),
    "road_model": ("string", "filtered_noise (paper) or spatial", None, None),
    "comfort_k": ("double_array", "ISO 2631-1 axis factors kx, ky, kz", None, None),
}
MODES = ("lockstep", "realtime")
#: Real time: the executor (the reset service, parameter services, latched topics) is visited between steps
#: this often, s. A visit builds rclpy's wait set over every entity of the process's nodes: ~1 ms with the
#: four nodes in one process, which at 1 kHz delays the next step's start; the step topics and the faults
#: are on the lean path (StepLoop) and not affected.
REALTIME_SERVICE_INTERVAL_S = 0.5


class EpisodeFailure(RuntimeError):
    """An episode could not finish: the message names what was missing; ``values`` go into the status."""

    def __init__(self, message: str, values: dict | None = None) -> None:
        super().__init__(message)
        self.values = values or {}


class EpisodeAborted(RuntimeError):
    """``/bus_dynamics/reset`` was called during the episode."""


class _BusBuffers:
    """The bus stepped by its compiled kernel on buffers made once: the lean step of both loops.

    ``kernels.advance`` is the call ``BusModel.advance`` (``bus_exchange``) makes; here the state is
    double-buffered (``values``, ``status``, ``event``: t_k; ``next_*``: t_k+1 after :meth:`advance`), the
    output table at t_k is filled in place, and the inputs (``road``, ``rate``, ``force``, ``steer``,
    ``setpoint``) are written by the caller, each checked on arrival (finite and within
    topics.INPUT_BOUNDS, steer within the model's [-1, 1] rad), so the model's own checks are not repeated."""

    def __init__(self, model: BusModel, state: BusState) -> None:
        batch = model.batch
        self.values, self.time_s, self.status, self.event = (np.array(part) for part in (
            state.values, state.time_s, state.status, state.event_time_s))
        self.setpoint = np.array(state.speed_setpoint_mps)
        self.next_values, self.next_status, self.next_event = (np.empty_like(part) for part in (
            self.values, self.status, self.event))
        self.table = np.empty((batch, kernels.N_OUTPUT_COLUMNS))
        self.road, self.rate, self.force, self.steer = (np.zeros((batch, 4)), np.zeros((batch, 4)),
                                                        np.zeros((batch, 4)), np.zeros(batch))
        self._tables, self._work = model._tables, model._work

    def advance(self, dt: float) -> None:
        """The output table at t_k and the state at t_k+1 (``next_*``) from the state and the inputs at t_k."""
        kernels.advance(self.values, self.time_s, self.status, self.event, self.road, self.rate, self.force,
                        self.steer, self.setpoint, dt, True, True, *self._tables, self.table, self.next_values,
                        self.next_status, self.next_event, self._work)
        self.time_s += dt  # (BusModel.advance's new state: time_s + dt)

    def swap(self) -> None:
        """t_k+1 becomes the current state."""
        self.values, self.next_values = self.next_values, self.values
        self.status, self.next_status = self.next_status, self.status
        self.event, self.next_event = self.next_event, self.event

    def state(self) -> BusState:
        return BusState(self.values, self.time_s, self.setpoint, self.status, self.event)

    def next_state(self) -> BusState:
        """The state after :meth:`advance` (its ``time_s`` already t_k+1)."""
        return BusState(self.next_values, self.time_s, self.setpoint, self.next_status, self.next_event)


def bus_parameter_names() -> list[tuple[str, object]]:
    """(ROS name, default) of every BusParameters field; the tyre's fields as ``tyre.<name>``."""
    defaults, tyre = BusParameters(), TyreParameters()
    names = [(field.name, getattr(defaults, field.name)) for field in dataclasses.fields(BusParameters)
             if field.name != "tyre"]
    names += [(f"tyre.{field.name}", getattr(tyre, field.name)) for field in dataclasses.fields(TyreParameters)]
    return names


class BusDynamicsNode(bench_node_class()):
    def __init__(self) -> None:
        super().__init__(topics.BUS_NODE)
        from diagnostic_msgs.msg import DiagnosticStatus
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu, JointState
        from std_msgs.msg import Float64
        from std_srvs.srv import Trigger

        self._declare_parameters()
        self._check(self._values(), self._bus_values())
        self.add_on_set_parameters_callback(self._on_set_parameters)

        qos = topics.topic_qos
        self._clock_publisher = self.create_publisher(Clock, topics.CLOCK, qos(topics.CLOCK))
        self._stroke = self.create_publisher(JointState, topics.STROKE, qos(topics.STROKE))
        self._imu = self.create_publisher(Imu, topics.IMU, qos(topics.IMU))
        self._tyre = self.create_publisher(JointState, topics.TYRE_LOAD, qos(topics.TYRE_LOAD))
        self._odometry = self.create_publisher(Odometry, topics.ODOMETRY, qos(topics.ODOMETRY))
        self._imu_batch = self.create_publisher(JointState, topics.IMU_BATCH, qos(topics.IMU_BATCH))
        self._episode = self.create_publisher(DiagnosticStatus, topics.EPISODE, qos(topics.EPISODE))
        self._status = self.create_publisher(DiagnosticStatus, topics.BUS_STATUS, qos(topics.BUS_STATUS))
        self._steps = StepLoop(self)  # the answers and the steer command on the lean path
        self._road_subscription = self._steps.subscribe(JointState, topics.ROAD, self._on_road, qos(topics.ROAD),
                                                        raw=True)
        self._force_subscription = self._steps.subscribe(JointState, topics.DAMPER_FORCE, self._on_force,
                                                         qos(topics.DAMPER_FORCE), raw=True)
        self._steer_subscription = self._steps.subscribe(Float64, topics.STEER_COMMAND, self._on_steer,
                                                         qos(topics.STEER_COMMAND))
        self._steps.subscribe(DiagnosticStatus, topics.EPISODE_FAULT, self._on_fault, qos(topics.EPISODE_FAULT))
        self.create_subscription(DiagnosticStatus, topics.EPISODE_READY, self._on_ready, qos(topics.EPISODE_READY))
        # the step topics' CDR (ehers_interfaces.wire), written into buffers made once, and the answers' readers
        self._writers = {topics.STROKE: wire.JointStateWriter(topics.CORNERS, ("position", "velocity")),
                         topics.CLOCK: wire.ClockWriter(), topics.IMU: wire.ImuWriter("passenger_point"),
                         topics.TYRE_LOAD: wire.JointStateWriter(topics.CORNERS, ("effort",)),
                         topics.ODOMETRY: wire.OdometryWriter("odom", "base_link")}
        self._readers = {topics.ROAD: wire.JointStateReader(), topics.DAMPER_FORCE: wire.JointStateReader()}
        self._input_names = {topics.ROAD: tuple(topics.CORNERS), topics.DAMPER_FORCE: tuple(topics.CORNERS)}
        self.create_service(Trigger, topics.START_EPISODE_SERVICE, self._on_start)
        self.create_service(Trigger, topics.RESET_SERVICE, self._on_reset)

        self._roads: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._forces: dict[int, np.ndarray] = {}
        # the episode's step bookkeeping for the input checks: steps, ns per step, the next step each input
        # topic is awaited for (lockstep: a stamp below it is a second message for a step already used), the
        # latest step requested, the current step (steer), the first fault (ends the episode)
        self._total_steps, self._step_ns, self._lockstep, self._batch = 0, 1, True, 1
        self._awaited = {topics.ROAD: 0, topics.DAMPER_FORCE: 0}
        self._requested = -1
        self._step = 0
        self._failure: EpisodeFailure | None = None
        self._acks: dict[str, object] = {}
        self._steer = 0.0
        self._counter = 0
        self._pending = None
        self._running: str | None = None
        self._abort = False

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        defaults = EpisodeConditions()
        for name, (kind, description, low, high) in CONDITION_PARAMETERS.items():
            default = getattr(defaults, name)
            if kind == "double":
                self.declare_parameter(name, float(default), float_descriptor(description, low, high))
            elif kind == "double_array":
                self.declare_parameter(name, [float(value) for value in default],
                                       typed_descriptor(description, "double_array"))
            else:
                self.declare_parameter(name, default, typed_descriptor(description, kind))
        self.declare_parameter("mode", "lockstep", typed_descriptor("lockstep or realtime", "string"))
        self.declare_parameter("batch", 1, typed_descriptor(
            f"buses per episode, 1..{batch_contract.MAX_BATCH} (1: the single-bus contract; batch_contract)", "integer"))
        self.declare_parameter("route", "", typed_descriptor(
            "a route document (JSON, docs/routes.md) to drive instead of the constant speed; empty: none", "string"))
        self.declare_parameter("step_timeout_s", 5.0, float_descriptor("lockstep: longest wait for a step's inputs, s", 1e-3, 3600.0))
        self.declare_parameter("ready_timeout_s", 20.0, float_descriptor("longest wait for the nodes' episode acknowledgements and topic matching, s", 0.1, 3600.0))
        self.declare_parameter("realtime_priority", 0, typed_descriptor(
            f"realtime: SCHED_FIFO priority 1..{realtime_priority.MAX_PRIORITY} of the process's threads during "
            "the episode (Linux, root or CAP_SYS_NICE); 0: normal scheduling", "integer"))
        self.declare_parameter("realtime_wait_fraction", 0.8, float_descriptor("realtime: share of a step spent waiting for its inputs", 0.0, 1.0))
        self.declare_parameter("ready_nodes", [topics.ROAD_NODE, topics.UNITS_NODE, topics.METRICS_NODE],
                               typed_descriptor("nodes that must acknowledge /episode before step 0", "string_array"))
        for name, default in bus_parameter_names():
            if isinstance(default, int) and not isinstance(default, bool):
                self.declare_parameter(name, default, typed_descriptor(f"BusParameters.{name}", "integer"))
            else:
                self.declare_parameter(name, float(default), float_descriptor(f"BusParameters.{name} (SI)"))

    def _values(self) -> dict[str, object]:
        names = (*CONDITION_PARAMETERS, "mode", "batch", "route", "realtime_priority")
        return {name: self.get_parameter(name).value for name in names}

    def _bus_values(self) -> dict[str, object]:
        return {name: self.get_parameter(name).value for name, _ in bus_parameter_names()}

    @staticmethod
    def _check(values: dict[str, object], bus_values: dict[str, object]) -> tuple[EpisodeConditions, BusParameters]:
        """Validate a full parameter set: the engine's EpisodeConditions and the model's BusParameters."""
        if values["mode"] not in MODES:
            raise ParameterError(f"mode = {values['mode']!r} is not one of the allowed values {', '.join(MODES)}")
        batch_contract.check_batch(values["batch"])
        check_integer("realtime_priority", values["realtime_priority"], 0, realtime_priority.MAX_PRIORITY)
        options = {name: values[name] for name in CONDITION_PARAMETERS}
        k = tuple(float(value) for value in options.pop("comfort_k"))
        if len(k) != 3:
            raise ParameterError(f"comfort_k = {list(k)!r} has {len(k)} values; three (kx, ky, kz) are required")
        conditions = EpisodeConditions(comfort_k=k, **options)
        if values["route"]:  # the route's steps must be the episode's (docs/graph.md, "Routes through the graph")
            route_setpoint(values["route"], conditions)
        tyre = TyreParameters(**{name[5:]: value for name, value in bus_values.items() if name.startswith("tyre.")})
        bus = BusParameters(tyre=tyre, **{name: value for name, value in bus_values.items() if "." not in name})
        return conditions, bus

    def _on_set_parameters(self, changes):
        values, bus_values = self._values(), self._bus_values()
        for parameter in changes:
            target = values if parameter.name in values else bus_values if parameter.name in bus_values else None
            if target is not None:
                target[parameter.name] = parameter.value
        try:
            self._check(values, bus_values)
        except (ParameterError, TypeError) as error:
            return refuse(str(error))
        return accept()

    # ------------------------------------------------------------------ callbacks
    def _fail(self, fault: topics.InputFault) -> None:
        """Keep the episode's first fault: the loop ends the episode with it at its next check."""
        if self._failure is None and self._running is not None:
            self._failure = EpisodeFailure(f"episode {self._running}: {fault}", fault.values)

    def _step_input(self, topic: str, data: bytes, store: dict, fields: tuple[str, ...]) -> None:
        """One answer on a step topic: its stamp must be a step of the episode, requested, and not seen
        before; its fields valid (topics.check_field). A fault ends the episode (:meth:`_fail`). Before step 0
        is requested nothing is awaited: a message then is a late answer to the last episode (the stores are
        cleared before step 0). A message with the expected names in order is read as views at known offsets
        (wire.JointStateReader.fields); any other is read by name (the same checks, the same faults)."""
        if self._running is None or self._requested < 0:
            return
        try:
            names = self._input_names[topic]
            reader = self._readers[topic]
            try:
                read = reader.fields(data, names, fields)
                message = reader.decode(data) if read is None else None
            except wire.WireError as error:
                raise topics.InputFault(f"{error} (step {self._requested})", topic, "", "", "malformed",
                                        self._requested) from None
            time_ns = message.stamp_ns if read is None else read[0]
            k = topics.step_of_stamp(topic, time_ns, self._step_ns, self._total_steps)
            if self._lockstep and k > self._requested:
                raise topics.InputFault(f"{topic}: stamp t = {time_ns} ns is step {k}, not requested yet (the "
                                        f"latest request is step {self._requested})", topic, "header.stamp", "",
                                        time_ns, k)
            if read is not None:  # names as expected: the bounds of each field (one row per bus: the forces)
                values = tuple(topics.check_field(part, topic, name, k, names) for part, name in zip(read[1:], fields))
                if topic == topics.DAMPER_FORCE:
                    values = tuple(part.reshape(self._batch, 4) for part in values)
            elif topic == topics.DAMPER_FORCE:  # one row per bus of the batch (batch_contract)
                values = tuple(batch_contract.input_member_values(message, name, self._batch, topic, k)
                               for name in fields)
            else:
                values = tuple(topics.input_corner_values(message, name, topic, k) for name in fields)
            previous = store.get(time_ns)
            if previous is not None or (self._lockstep and k < self._awaited[topic]):
                other = None if previous is None else any(not np.array_equal(a, b) for a, b in zip(previous, values))
                raise topics.duplicate_fault(self, topic, k, other)
        except topics.InputFault as fault:
            self._fail(fault)
            return
        store[time_ns] = values

    def _on_road(self, message) -> None:
        self._step_input(topics.ROAD, message, self._roads, ("position", "velocity"))

    def _on_force(self, message) -> None:
        self._step_input(topics.DAMPER_FORCE, message, self._forces, ("effort",))

    def _on_fault(self, message) -> None:
        values = topics.values_dict(message.values)
        if self._running is not None and values.get("episode_id") == self._running and self._failure is None:
            self._failure = EpisodeFailure(f"episode {self._running}: {message.name}: {message.message}",
                                           {key: value for key, value in values.items() if key.startswith("fault_")})

    def _on_ready(self, message) -> None:
        self._acks.setdefault(message.message, {})[message.name] = message

    def _on_steer(self, message) -> None:
        try:
            topics.check_field(np.array([message.data]), topics.STEER_COMMAND, "data", self._step)
        except topics.InputFault as fault:
            if self._running is None:  # between episodes: refused, nothing to end
                self.get_logger().warning(f"{fault}; refused")
            self._fail(fault)
            return
        self._steer = float(message.data)

    def _on_start(self, request, response):
        if self._running is not None or self._pending is not None:
            response.success, response.message = False, f"episode {self._running or self._pending[0]} is running"
            return response
        conditions, bus = self._check(self._values(), self._bus_values())
        self._counter += 1
        episode_id = str(self._counter)
        self._pending = (episode_id, conditions, bus, self.get_parameter("mode").value == "realtime",
                         int(self.get_parameter("batch").value), self.get_parameter("route").value,
                         int(self.get_parameter("realtime_priority").value))
        response.success, response.message = True, episode_id
        return response

    def _on_reset(self, request, response):
        running = self._running or (self._pending[0] if self._pending else None)
        self._pending = None
        self._abort = self._running is not None
        response.success = True
        response.message = f"episode {running} aborted" if running else "no episode running"
        return response

    # ------------------------------------------------------------------ the loop
    def run(self, executor) -> None:
        self._steps.attach(executor)
        while self.context.ok():
            self._steps.spin_once(0.05)
            if self._pending is None:
                continue
            episode_id, conditions, bus, realtime, batch, route, priority = self._pending
            self._pending, self._running, self._abort = None, episode_id, False
            self.get_logger().info(f"episode {episode_id} started ({conditions_summary(conditions)})")
            started = time.perf_counter()
            stats: dict[str, object] = {}
            try:
                with realtime_priority.fifo_priority(priority if realtime else 0) as applied:
                    if applied.refusal:
                        self.get_logger().warning(f"episode {episode_id}: {applied.refusal}; normal scheduling")
                    stats = self._run_episode(episode_id, conditions, bus, realtime, batch, route)
                if realtime:
                    stats["realtime_priority"] = applied.priority
                state, message, ok = "finished", "", True
            except EpisodeAborted:
                state, message, ok = "aborted", f"episode {episode_id} aborted by {topics.RESET_SERVICE}", False
            except (EpisodeFailure, ParameterError) as error:
                state, message, ok = "failed", str(error), False
                stats = getattr(error, "values", {})
            wall = time.perf_counter() - started
            values = {"episode_id": episode_id, "state": state, "realtime": str(realtime).lower(),
                      "wall_time_s": wall, **stats}
            self._status.publish(topics.status_message(topics.BUS_NODE, message, values, ok=ok))
            if ok:
                self.get_logger().info(episode_end_text(episode_id, state, f"{stats.get('steps', '?')} steps in {wall:.3f} s"))
            else:
                self.get_logger().error(episode_end_text(episode_id, state, message))
            self._running = None

    def _spin_until(self, predicate, deadline: float, describe) -> bool:
        """Spin until ``predicate()``; past ``deadline`` (monotonic) raise EpisodeFailure(describe())."""
        while not predicate():
            if self._failure is not None:
                raise self._failure
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                if describe is None:
                    return False
                raise EpisodeFailure(describe())
            self._steps.spin_once(min(remaining, 0.05))
            if self._abort:
                raise EpisodeAborted()
        return True

    def _handshake(self, episode_id: str, announcement: topics.EpisodeAnnouncement) -> None:
        ready_nodes = list(self.get_parameter("ready_nodes").value)
        timeout = self.get_parameter("ready_timeout_s").value
        deadline = time.monotonic() + timeout
        self._episode.publish(topics.announcement_message(announcement))
        acks = lambda: self._acks.get(episode_id, {})  # noqa: E731
        self._spin_until(lambda: all(node in acks() for node in ready_nodes), deadline, lambda: (
            f"episode {episode_id}: no acknowledgement on {topics.EPISODE_READY} from "
            f"{', '.join(node for node in ready_nodes if node not in acks())} within {timeout:g} s (is the node running?)"))
        refused = [ack for ack in acks().values() if not topics.is_ok(ack)]
        if refused:
            raise EpisodeFailure(f"episode {episode_id}: {refused[0].name} refused it: "
                                 f"{topics.values_dict(refused[0].values).get('error', '')}")
        try:  # the step exchange's own topics (an outside rig does not acknowledge)
            wait_for_matches([self._road_subscription, self._force_subscription], [self._stroke, self._clock_publisher],
                             max(0.0, deadline - time.monotonic()))
            wait_for_answerers(self, [topics.ROAD, topics.DAMPER_FORCE], [topics.STROKE, topics.CLOCK],
                               max(0.0, deadline - time.monotonic()))
            wait_for_every_publisher(self, [self._steer_subscription], max(0.0, deadline - time.monotonic()))
        except RuntimeError as error:
            raise EpisodeFailure(f"episode {episode_id}: {error}") from None

    def _run_episode(self, episode_id: str, conditions: EpisodeConditions, bus: BusParameters, realtime: bool,
                     batch: int = 1, route: str = ""):
        """One episode of ``batch`` buses in lockstep on one road (batch_contract), at constant speed or on
        ``route`` (a route document, ehers_interfaces.route: every bus gets its speed command). With one bus
        a failure of its model ends the episode; in a batch the failed member's state stays frozen (as in
        engine.run_episode), its status rides on IMU_BATCH and the episode goes on for the others."""
        announcement = topics.EpisodeAnnouncement(episode_id, conditions, bus.wheelbase_m, bus.track_front_m,
                                                  bus.gravity_mps2, realtime, batch, route)
        start, command = route_command(route, conditions, bus) if route else (conditions.speed_mps, None)
        self._roads.clear()
        self._forces.clear()
        self._failure, self._requested = None, -1  # the last episode's fault is not this one's
        model = BusModel(bus, batch=batch)
        if realtime:  # the kernels' first call loads them (~0.4 s): on a throwaway model, before the schedule starts
            spare, zeros = BusModel(bus, batch=batch), np.zeros((batch, 4))
            bus_exchange(spare, spare.initial_state(start), zeros, zeros, zeros, np.zeros(batch), conditions.step_s)
        if batch != self._batch:
            self._batch_writers(batch)
        self._batch = batch
        state = model.initial_state(start)
        self._handshake(episode_id, announcement)
        self._roads.clear()  # again: an answer to an aborted episode's last step may have come in meanwhile
        self._forces.clear()
        dt, step_ns, total = conditions.step_s, announcement.step_ns, conditions.total_steps
        self._total_steps, self._step_ns, self._lockstep = total, step_ns, not realtime
        self._awaited = dict.fromkeys(self._awaited, 0)
        self._requested, self._step, self._failure = -1, 0, None
        late_steps, lateness = 0, np.zeros(total)
        started = time.monotonic()
        if realtime:
            state, late_steps, lateness = self._realtime_steps(episode_id, model, state, dt, step_ns, total,
                                                               command, started)
        else:
            state = self._lockstep_steps(episode_id, model, state, dt, step_ns, total,
                                         self.get_parameter("step_timeout_s").value, command)
        wall = time.monotonic() - started
        members = ({"bus_status": int(state.status[0])} if batch == 1 else
                   {"batch": batch, **{f"{m}/bus_status": int(code) for m, code in enumerate(state.status)}})
        stats = {"steps": total, **members, "late_steps": late_steps,
                 "steps_per_s": total / wall if wall > 0 else math.inf, "real_time_factor": total * dt / wall}
        if realtime:
            stats.update(jitter_p99_s=float(np.percentile(lateness, 99)), jitter_max_s=float(lateness.max()),
                         jitter_mean_s=float(lateness.mean()))
        return stats

    def _realtime_steps(self, episode_id: str, model: BusModel, state: BusState, dt: float, step_ns: int,
                        total: int, command, started: float) -> tuple[BusState, int, np.ndarray]:
        """The real-time steps (docs/graph.md "Real time"): step k starts at ``started`` + k dt, its inputs are
        waited for until ``realtime_wait_fraction`` of the step, else the latest ones are used and the step is
        counted late. Returns the state after the last step, the late steps and each step's start lateness, s."""
        batch = model.batch
        wait_fraction = self.get_parameter("realtime_wait_fraction").value
        lateness, late_steps = np.zeros(total), 0
        serve_every = max(1, round(REALTIME_SERVICE_INTERVAL_S / dt))
        bus = _BusBuffers(model, state)
        request, outputs = self._request_sender(batch), self._output_sender(batch, bus.table)
        road = rate = force = None
        for k in range(total):
            time_ns = k * step_ns
            self._step = k
            scheduled = started + k * dt
            self._spin_until(lambda: False, scheduled, None)
            lateness[k] = time.monotonic() - scheduled
            request(time_ns, bus.values)
            present = lambda: time_ns in self._roads and time_ns in self._forces  # noqa: E731
            on_time = self._spin_until(present, scheduled + wait_fraction * dt, None)
            if not on_time:
                self._drain()
                late_steps += not present()
            road, rate = _latest(self._roads, time_ns, (road, rate) if road is not None else (np.zeros(4), np.zeros(4)))
            (force,) = _latest(self._forces, time_ns, (force,) if force is not None else (np.zeros((batch, 4)),))
            self._prune(time_ns)
            if self._failure is not None:  # a bad input (of this step, or a late one reported meanwhile)
                raise self._failure
            bus.road[:] = road  # every bus on the one road
            bus.rate[:] = rate
            bus.force[:] = force
            bus.steer.fill(self._steer)
            if command is not None:  # a route: step k's speed command, as ehers_cosim.drive.run_drive gives it
                bus.setpoint[:] = command[k]
            bus.advance(dt)
            if batch == 1 and bus.next_status[0]:
                self._model_failed(episode_id, bus.next_state(), k, dt)
            outputs(time_ns, bus.values, bus.next_status)
            if k % serve_every == 0:
                self._steps.serve_if_due()  # the reset service, acknowledgements: between steps
            if self._abort:
                raise EpisodeAborted()
            bus.swap()
        return bus.state(), late_steps, lateness

    def _lockstep_steps(self, episode_id: str, model: BusModel, state: BusState, dt: float, step_ns: int, total: int,
                        timeout: float, command) -> BusState:
        """The lockstep's steps (docs/graph.md "Lockstep"); returns the state after the last. Per step k: the
        road and the forces stamped t_k (waited for at most ``timeout``), one compiled bus step
        (``kernels.advance`` with the outputs at t_k and the state at t_k+1, the call ``bus_exchange`` makes,
        as the engine's compiled loop calls it), the request of step k+1, the outputs at t_k.

        Fewer Python calls per step than ``bus_exchange``: :class:`_BusBuffers`; ``command``: a route's speed
        command per step."""
        batch = model.batch
        bus = _BusBuffers(model, state)
        road, rate, force, steer = bus.road, bus.rate, bus.force, bus.steer
        roads, forces, awaited, spin = self._roads, self._forces, self._awaited, self._steps
        monotonic = time.monotonic
        request, outputs = self._request_sender(batch), self._output_sender(batch, bus.table)
        for k in range(total):
            time_ns = k * step_ns
            self._step = k
            if k == 0:
                request(time_ns, bus.values)
            deadline = None
            while time_ns not in roads or time_ns not in forces:
                if self._failure is not None:
                    raise self._failure
                now = monotonic()
                if deadline is None:
                    deadline = now + timeout
                elif now >= deadline:
                    missing = " and ".join(topic for topic, store in ((topics.ROAD, roads), (topics.DAMPER_FORCE, forces))
                                           if time_ns not in store)
                    raise EpisodeFailure(f"episode {episode_id}: timeout after {timeout:g} s waiting for {missing} at "
                                         f"t = {time_ns * 1e-9:.6f} s (step {k})")
                spin.spin_once(min(deadline - now, 0.05))
                if self._abort:
                    raise EpisodeAborted()
            (road_k, rate_k), (force_k,) = roads.pop(time_ns), forces.pop(time_ns)
            awaited[topics.ROAD] = awaited[topics.DAMPER_FORCE] = k + 1
            if self._failure is not None:  # a bad input (of this step, or a late one reported meanwhile)
                raise self._failure
            road[:] = road_k  # every bus on the one road
            rate[:] = rate_k
            force[:] = force_k
            steer.fill(self._steer)
            if command is not None:  # a route: step k's speed command, as ehers_cosim.drive.run_drive gives it
                bus.setpoint[:] = command[k]
            bus.advance(dt)
            if batch == 1 and bus.next_status[0]:
                self._model_failed(episode_id, bus.next_state(), k, dt)
            if k + 1 < total:  # the next request first: the units work while we publish
                request(time_ns + step_ns, bus.next_values)
            outputs(time_ns, bus.values, bus.next_status)
            spin.serve_if_due()  # the reset service, acknowledgements: between steps
            if self._abort:
                raise EpisodeAborted()
            bus.swap()
        return bus.state()

    def _request_sender(self, batch: int):
        """``send(time_ns, values)``: step k's request from the state values (batch, N_STATES) at t_k: the
        strokes (ehers_units answer; first, their answer takes longer) and the time (road_profile answers)."""
        stroke_writer, clock_writer = self._writers[topics.STROKE].encode, self._writers[topics.CLOCK].encode
        send_stroke, send_clock = self._stroke.handle.publish_raw, self._clock_publisher.handle.publish_raw
        step_ns = self._step_ns

        def send(time_ns: int, values: np.ndarray) -> None:
            self._requested = time_ns // step_ns
            send_stroke(stroke_writer(time_ns, position=values[:, STROKES], velocity=values[:, STROKE_RATES]))
            send_clock(clock_writer(time_ns))

        return send

    def _output_sender(self, batch: int, table: np.ndarray):
        """``send(time_ns, values, status)``: the outputs at t_k from the kernel's output ``table`` (filled in
        place each step), the state values at t_k and the status after the step: one bus's IMU, tyre loads
        and odometry, or a batch's (:meth:`_publish_batch_outputs`), each while someone subscribes."""
        if batch > 1:
            def send_batch(time_ns: int, values: np.ndarray, status: np.ndarray) -> None:
                self._publish_batch_outputs(time_ns, _outputs_from_table(table, status), status)

            return send_batch
        writers, row = self._writers, table[0]
        imu_writer, tyre_writer = writers[topics.IMU].encode, writers[topics.TYRE_LOAD].encode
        odometry_writer = writers[topics.ODOMETRY].encode  # (the odometry at t_k: ``values``, the state then)
        imu, tyre, odometry = self._imu.handle, self._tyre.handle, self._odometry.handle
        angular = row[kernels.OUT_OMEGA:kernels.OUT_OMEGA + 3]
        specific_force = row[kernels.OUT_SPECIFIC_FORCE:kernels.OUT_SPECIFIC_FORCE + 3]
        tyre_load = row[kernels.OUT_TYRE_LOAD:kernels.OUT_TYRE_LOAD + 4]
        roll_pitch_yaw = slice(kernels.OUT_ROLL, kernels.OUT_YAW + 1)
        quaternion = topics.quaternion_from_euler

        def send(time_ns: int, values: np.ndarray, status: np.ndarray) -> None:
            if imu.get_subscription_count():
                imu.publish_raw(imu_writer(time_ns, quaternion(*row[roll_pitch_yaw].tolist()), angular, specific_force))
            if tyre.get_subscription_count():
                tyre.publish_raw(tyre_writer(time_ns, effort=tyre_load))
            if odometry.get_subscription_count():  # (only a recorder subscribes)
                state = BusState(values, None, None, status, None)  # (the properties read ``values`` only)
                odometry.publish_raw(odometry_writer(time_ns, state.position[0],
                                                     quaternion(*state.euler_angles[0].tolist()),
                                                     state.velocity_body[0], state.angular_velocity[0]))

        return send

    def _model_failed(self, episode_id: str, state, k: int, dt: float) -> None:
        """The bus model flagged its state (BusState.status, ehers_vehicle.bus): the episode fails, naming it."""
        code = int(state.status[0])
        raise EpisodeFailure(
            f"episode {episode_id}: the bus model failed ({status_name(code)}, bus_status {code}) in step {k} "
            f"(t_k = {k * dt:.6f} s; flagged at t = {float(state.event_time_s[0]):.6f} s): the episode has no valid scores",
            {"bus_status": code, "steps": k + 1, "fault_topic": "", "fault_field": "bus_status", "fault_corner": "",
             "fault_value": status_name(code), "fault_step": k})

    def _drain(self, limit: int = 8) -> None:
        """Take in what has arrived without waiting (real time, behind schedule)."""
        for _ in range(limit):
            before = len(self._roads) + len(self._forces)
            self._steps.spin_once(0.0)
            if len(self._roads) + len(self._forces) == before:
                return

    def _prune(self, time_ns: int) -> None:
        for store in (self._roads, self._forces):
            for stamp in [stamp for stamp in store if stamp <= time_ns]:
                del store[stamp]

    def _batch_writers(self, batch: int) -> None:
        """The per-step writers of the strokes, tyre loads and IMU_BATCH for a batch of ``batch`` buses (names
        ``"<member>/<corner>"``, batch_contract; the single-bus names for one)."""
        names = batch_contract.joint_names(batch)
        self._input_names[topics.DAMPER_FORCE] = names
        self._writers[topics.STROKE] = wire.JointStateWriter(names, ("position", "velocity"))
        self._writers[topics.TYRE_LOAD] = wire.JointStateWriter(names, ("effort",))
        self._writers[topics.IMU_BATCH] = wire.JointStateWriter(batch_contract.imu_names(batch), ("position",))

    def _publish_batch_outputs(self, time_ns: int, outputs, status) -> None:
        """A batch's outputs at t_k: IMU_BATCH (with each member's status after the step) and the tyre loads,
        each while someone subscribes (no Imu, no odometry: batch_contract)."""
        writers = self._writers
        if topics.has_subscribers(self._imu_batch):
            self._imu_batch.publish(writers[topics.IMU_BATCH].encode(
                time_ns, position=batch_contract.imu_batch_table(outputs, status)))
        if topics.has_subscribers(self._tyre):
            self._tyre.publish(writers[topics.TYRE_LOAD].encode(time_ns, effort=outputs.tyre_load))


def _latest(store: dict, time_ns: int, fallback):
    """The input stamped t_k, else the latest one before it, else ``fallback`` (real-time mode)."""
    stamps = [stamp for stamp in store if stamp <= time_ns]
    return store[max(stamps)] if stamps else fallback


def main(argv=None) -> int:
    return main_for(BusDynamicsNode, argv)


if __name__ == "__main__":
    sys.exit(main())
