"""``ehers_units`` node: the four EHERS units of the bus (ehers_suspension model, no physics here).

Each ``/bus_dynamics/stroke`` message at t_k (stroke, stroke rate per corner) is one call of
``EhersUnits.step`` (ARCHITECTURE.md co-simulation scheme, step 3); the node answers, stamped with the same
t_k, ``/ehers_units/damper_force`` (effort = force, N) and ``/ehers_units/generator`` (position = current A,
velocity = voltage V, effort = load resistance applied, ohm).

ROS parameters: every :class:`EhersParameters` field (SI, same name, range in the descriptor), and the
safe range of the load-resistance command. A change is checked by building the parameter set (the
dataclass's own validation, cross-field rules included); a refused change keeps the old values and says
why. Accepted changes apply from the next episode (an episode runs on one parameter set per bus).

A batch episode (``/episode`` batch B > 1, ehers_interfaces.batch_contract) runs B parameter sets: DOUBLE_ARRAY
parameters ``batch.<field>`` hold each member's value of a field (length B; empty: the field's scalar
parameter for every member). A change is checked member by member (the message names the member); every
non-empty array must have one length, and an episode whose B differs from it is refused at its start. The
per-corner topics then carry 4 B entries named "<member>/<corner>".

``/ehers_units/load_resistance_cmd`` (std_msgs/Float64MultiArray, 4 values LF, LR, RF, RR or 1 for all,
ohm): semi-active control by switching the electrical load; clamped to
[min_load_resistance_ohm, max_load_resistance_ohm]; reset at each episode start. A command that is
malformed (not 1 or 4 values), not finite or beyond the physical bounds (``topics.INPUT_BOUNDS``) during an
episode ends it: the node reports it on ``/episode/fault`` (the bus stops with it) and answers no more
strokes of that episode.
"""
from __future__ import annotations

import array
import dataclasses
import sys

import numpy as np

from ehers_interfaces import batch_contract, wire
from ehers_interfaces import topics
from ehers_interfaces.ros_node import (
    EpisodeParticipant,
    StepLoop,
    accept,
    bench_node_class,
    float_descriptor,
    main_for,
    refuse,
    wait_for_every_publisher,
)
from ehers_common.validation import ParameterError
from ehers_suspension import parameters as parameter_module
from ehers_suspension.parameters import EhersParameters
from ehers_suspension.kernels import INPUTS_OK, OUTPUT_NAMES, unit_step
from ehers_suspension.unit import EhersUnits, UnitState

#: Safe range of the load-resistance command, ohm (defaults; ROS parameters).
DEFAULT_MIN_LOAD_RESISTANCE_OHM = 1.0
DEFAULT_MAX_LOAD_RESISTANCE_OHM = 1000.0
RESISTANCE_LIMITS = ("min_load_resistance_ohm", "max_load_resistance_ohm")


_STROKE_FIELDS = ("position", "velocity")
#: Rows of the units kernel's output table (kernels.OUTPUT_NAMES) the answers carry.
_FORCE_ROW, _CURRENT_ROW, _VOLTAGE_ROW = (OUTPUT_NAMES.index(name) for name in ("damper_force", "current", "voltage"))


@dataclasses.dataclass
class _UnitBuffers:
    """An episode's step buffers: the kernel's inputs, its state (shaft speeds, currents) and a spare pair
    for the next state (swapped each step), its output table, the expected stroke names, the publishers'
    handles (the CDR bytes go to ``publish_raw``: no rclpy message)."""

    names: tuple
    coefficients: np.ndarray
    substeps: int
    resistance: np.ndarray  # the parameters' load resistance, flat (EhersUnits.step's default)
    stroke: np.ndarray
    stroke_rate: np.ndarray
    state: tuple
    spare: tuple
    out: np.ndarray
    force_send: object
    generator: object
    command_source: object = None
    command: np.ndarray | None = None

    @classmethod
    def of(cls, units: EhersUnits, names: tuple, force, generator) -> "_UnitBuffers":
        size = len(names)
        initial = units.initial_state()  # as EhersUnits.step would start from it
        return cls(tuple(names), units._coefficients, units.substeps,
                   np.ascontiguousarray(units._resistance, dtype=float).reshape(-1), np.empty(size), np.empty(size),
                   (np.array(initial.shaft_speed, dtype=float).reshape(-1), np.array(initial.current, dtype=float).reshape(-1)),
                   (np.empty(size), np.empty(size)), np.empty((len(OUTPUT_NAMES), size)), force.handle.publish_raw,
                   generator.handle)


def parameter_ranges() -> dict[str, tuple[float | None, float | None, str]]:
    """(low, high, unit) of each EhersParameters field, from the dataclass's own table."""
    return {name: (low, high, unit) for name, (low, high, _, _, unit) in parameter_module.PARAMETER_RANGES.items()}


def _batch_descriptor(name: str):
    """The descriptor of ``batch.<name>``: a double array (declared empty, hence dynamically typed: rclpy
    takes an empty default for a byte array; the set callback admits only doubles)."""
    from rcl_interfaces.msg import ParameterDescriptor

    return ParameterDescriptor(description=f"EhersParameters.{name} of each batch member (DOUBLE_ARRAY, length B; "
                                           "empty: the scalar parameter for all)", dynamic_typing=True)


class EhersUnitsNode(bench_node_class()):
    def __init__(self) -> None:
        super().__init__(topics.UNITS_NODE)
        from diagnostic_msgs.msg import DiagnosticStatus
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        defaults = EhersParameters()
        for name, (low, high, unit) in parameter_ranges().items():
            self.declare_parameter(name, float(getattr(defaults, name)),
                                   float_descriptor(f"EhersParameters.{name}, {unit}", low, high))
        self.declare_parameter(RESISTANCE_LIMITS[0], DEFAULT_MIN_LOAD_RESISTANCE_OHM,
                               float_descriptor("lowest load resistance a command may set, ohm", 1e-3, 1e6))
        self.declare_parameter(RESISTANCE_LIMITS[1], DEFAULT_MAX_LOAD_RESISTANCE_OHM,
                               float_descriptor("highest load resistance a command may set, ohm", 1e-3, 1e6))
        for name in EhersParameters.field_names():  # per-member values of a batch episode (batch_contract)
            self.declare_parameter(batch_contract.batch_parameter_name(name), [], _batch_descriptor(name))
        self._check(self._values())  # a bad parameter file stops the node here, with the reason
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._force = self.create_publisher(JointState, topics.DAMPER_FORCE, topics.topic_qos(topics.DAMPER_FORCE))
        self._generator = self.create_publisher(JointState, topics.GENERATOR, topics.topic_qos(topics.GENERATOR))
        self._fault = self.create_publisher(DiagnosticStatus, topics.EPISODE_FAULT, topics.topic_qos(topics.EPISODE_FAULT))
        self._steps = StepLoop(self)  # the commands too: one taken before a stroke applies to that step
        stroke = self._steps.subscribe(JointState, topics.STROKE, self._on_stroke, topics.topic_qos(topics.STROKE),
                                       raw=True)
        self._commands = self._steps.subscribe(Float64MultiArray, topics.LOAD_RESISTANCE_COMMAND,
                                               self._on_resistance_command,
                                               topics.topic_qos(topics.LOAD_RESISTANCE_COMMAND), raw=True)
        self._stroke_reader = wire.JointStateReader()  # the CDR bytes in, the answers' CDR filled again each step
        self._force_writer = wire.JointStateWriter(topics.CORNERS, ("effort",))  # replaced for a batch episode
        self._generator_writer = wire.JointStateWriter(topics.CORNERS)
        self._units: EhersUnits | None = None
        self._buffers: _UnitBuffers | None = None
        self._batch = 1
        self._dt = 0.0
        self._step_ns = 1
        self._resistance_command: np.ndarray | None = None
        self._next_step = 0  # the step the next stroke message is for (a command applies from it)
        self._faulted = False
        self._episode = EpisodeParticipant(self, self._prepare, subscriptions=[stroke], publishers=[self._force])

    # ------------------------------------------------------------------ parameters
    def _values(self) -> dict[str, object]:
        names = (*EhersParameters.field_names(), *RESISTANCE_LIMITS,
                 *(batch_contract.batch_parameter_name(name) for name in EhersParameters.field_names()))
        return {name: self.get_parameter(name).value for name in names}

    @staticmethod
    def _check(values: dict[str, object]) -> list[EhersParameters]:
        """The parameter set of every member (one without batch arrays), each validated by the dataclass."""
        low, high = values[RESISTANCE_LIMITS[0]], values[RESISTANCE_LIMITS[1]]
        if not low < high:
            raise ParameterError(f"{RESISTANCE_LIMITS[0]} = {low!r} ohm is outside the allowed range "
                                 f"< {RESISTANCE_LIMITS[1]} = {high!r} ohm")
        fields = EhersParameters.field_names()
        arrays = {name: [float(value) for value in values[batch_contract.batch_parameter_name(name)]]
                  for name in fields}
        lengths = {name: len(column) for name, column in arrays.items() if column}
        if len(set(lengths.values())) > 1:
            shown = ", ".join(f"{batch_contract.batch_parameter_name(name)} {length}" for name, length in lengths.items())
            raise ParameterError(f"the batch.* parameters have different lengths ({shown}); one length B "
                                 "(or empty) is required")
        count = next(iter(lengths.values()), 0)
        if count == 0:
            return [EhersParameters(**{name: values[name] for name in fields})]
        members = []
        for member in range(count):
            try:
                members.append(EhersParameters(**{name: arrays[name][member] if name in lengths else values[name]
                                                  for name in fields}))
            except ParameterError as error:
                raise ParameterError(f"batch member {member}: {error}") from None
        return members

    def _on_set_parameters(self, changes):
        values = self._values()
        for parameter in changes:
            if parameter.name not in values:
                continue
            if parameter.name.startswith(batch_contract.BATCH_PREFIX):
                value = parameter.value
                if not isinstance(value, (list, tuple, array.array)) or not all(isinstance(item, float) for item in value):
                    return refuse(f"{parameter.name} = {value!r} is not a list of doubles (SI units), one per batch member")
            elif not isinstance(parameter.value, float):
                return refuse(f"{parameter.name} = {parameter.value!r} is not a double (SI units)")
            values[parameter.name] = parameter.value
        try:
            self._check(values)
        except ParameterError as error:
            return refuse(str(error))
        return accept()

    # ------------------------------------------------------------------ episode
    def _prepare(self, announcement: topics.EpisodeAnnouncement) -> None:
        members = self._check(self._values())
        batch = announcement.batch
        if len(members) != batch and not (batch == 1 and len(members) == 1):
            raise ParameterError(f"the episode has batch {batch} but ehers_units holds {len(members)} parameter "
                                 f"set(s) (batch.* parameters of length {len(members)}); set them to length {batch}")
        parameters = EhersParameters.stack(members)  # as engine.run_episode's callers batch them
        wait_for_every_publisher(self, [self._commands])  # a controller that joined just now
        if batch != self._batch:  # the answers' names: "<member>/<corner>" for a batch (batch_contract)
            self._force_writer = wire.JointStateWriter(batch_contract.joint_names(batch), ("effort",))
            self._generator_writer = wire.JointStateWriter(batch_contract.joint_names(batch))
        self._batch = batch
        self._units = EhersUnits(parameters, shape=(batch, 4))
        self._buffers = _UnitBuffers.of(self._units, batch_contract.joint_names(batch), self._force, self._generator)
        self._dt = announcement.conditions.step_s
        if announcement.realtime:  # the kernels' first call loads them (~0.1-0.4 s): on a throwaway, before step 0
            spare, zeros = EhersUnits(parameters, shape=(batch, 4)), np.zeros((batch, 4))
            spare.step(spare.initial_state(), zeros, zeros, self._dt)
        self._step_ns = announcement.step_ns
        self._resistance_command = None
        self._next_step, self._faulted = 0, False
        self._default_resistance = np.broadcast_to(
            np.asarray(parameters.load_resistance, dtype=float).reshape(-1, 1), (batch, 4)).copy()

    def _report(self, fault: topics.InputFault) -> None:
        """A bad input: logged, and during an episode sent on ``/episode/fault`` (the bus ends the episode)."""
        self.get_logger().error(str(fault))
        episode = self._episode.current
        if episode is not None and self._units is not None and not self._faulted:
            self._faulted = True
            self._fault.publish(topics.fault_message(self.get_name(), episode.episode_id, fault))

    def _on_resistance_command(self, data: bytes) -> None:
        try:
            try:
                values = wire.decode_float64_multi_array(data)
            except wire.WireError as error:
                raise topics.InputFault(f"{topics.LOAD_RESISTANCE_COMMAND}: {error} (step {self._next_step})",
                                        topics.LOAD_RESISTANCE_COMMAND, "data", "", "malformed", self._next_step) from None
            if values.size not in (1, 4):
                raise topics.InputFault(
                    f"{topics.LOAD_RESISTANCE_COMMAND}: data has {values.size} values at step {self._next_step}; "
                    "1 (all corners) or 4 (LF, LR, RF, RR) are required", topics.LOAD_RESISTANCE_COMMAND, "data",
                    "", f"{values.size} values", self._next_step)
            topics.check_field(values, topics.LOAD_RESISTANCE_COMMAND, "data", self._next_step)
        except topics.InputFault as fault:
            self._report(fault)
            return
        low, high = (self.get_parameter(name).value for name in RESISTANCE_LIMITS)
        self._resistance_command = np.clip(np.broadcast_to(values, (4,)), low, high)

    def _on_stroke(self, data: bytes) -> None:
        if self._units is None or self._faulted:
            return
        reader = self._stroke_reader
        try:  # the bus's own topic: a malformed one (an outside bus) is reported, not a crash
            read = reader.fields(data, self._buffers.names, _STROKE_FIELDS)  # the usual names: views at known offsets
            message = reader.decode(data) if read is None else None
        except wire.WireError as error:
            self._report(topics.InputFault(str(error), topics.STROKE, "", "", "malformed", self._next_step))
            return
        if read is not None:
            time_ns, stroke, stroke_rate = read
            self._next_step = time_ns // self._step_ns + 1
        else:  # other names or order: read by name
            time_ns = message.stamp_ns
            self._next_step = time_ns // self._step_ns + 1
            batch = self._batch
            try:
                stroke = batch_contract.member_values(message, "position", batch, topics.STROKE)
                stroke_rate = batch_contract.member_values(message, "velocity", batch, topics.STROKE)
            except ParameterError as error:
                self._report(topics.InputFault(str(error), topics.STROKE, "position", "", "", self._next_step - 1))
                return
        self._answer(time_ns, stroke, stroke_rate)

    def _answer(self, time_ns: int, stroke, stroke_rate) -> None:
        """One step of the units (the call ``EhersUnits.step`` makes: ``kernels.unit_step``, on buffers made
        once for the episode) and its answers: the damper forces, and the generator while someone subscribes."""
        buffers = self._buffers
        buffers.stroke[:] = stroke.reshape(-1)
        buffers.stroke_rate[:] = stroke_rate.reshape(-1)
        command = self._resistance_command
        if command is None:
            resistance, shown = buffers.resistance, self._default_resistance
        else:
            if command is not buffers.command_source:  # a new command: its flat form once
                buffers.command_source = command
                buffers.command = np.ascontiguousarray(np.broadcast_to(command, (self._batch, 4))).reshape(-1)
            resistance = shown = buffers.command
        speed, current = buffers.state
        new_speed, new_current = buffers.spare
        out = buffers.out
        if unit_step(buffers.coefficients, buffers.stroke, buffers.stroke_rate, resistance, speed, current, self._dt,
                     buffers.substeps, new_speed, new_current, out) != INPUTS_OK:  # the model's own error, naming it
            shape = (self._batch, 4)
            self._units.step(UnitState(shaft_speed=speed.reshape(shape), current=current.reshape(shape)),
                             stroke.reshape(shape), stroke_rate.reshape(shape), self._dt,
                             load_resistance_ohm=None if command is None else resistance.reshape(shape))
            raise AssertionError("the units' kernel refused inputs that EhersUnits.step accepts")  # pragma: no cover
        buffers.state, buffers.spare = buffers.spare, buffers.state
        buffers.force_send(self._force_writer.encode(time_ns, effort=out[_FORCE_ROW]))
        if buffers.generator.get_subscription_count():
            buffers.generator.publish_raw(self._generator_writer.encode(
                time_ns, position=out[_CURRENT_ROW], velocity=out[_VOLTAGE_ROW], effort=shown))

    def run(self, executor) -> None:
        self._steps.spin(executor)


def main(argv=None) -> int:
    return main_for(EhersUnitsNode, argv)


if __name__ == "__main__":
    sys.exit(main())
