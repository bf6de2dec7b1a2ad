"""The topic contract of the EHERS Bench ROS 2 graph, in one place: names, types, QoS, field meanings.

Only standard message types (common_interfaces, rosgraph_msgs, std_srvs, rcl_interfaces), so a rig or a
controller written by someone else needs nothing of ours. Per-corner quantities are
``sensor_msgs/JointState`` with ``name = [LF, LR, RF, RR]`` (ARCHITECTURE.md corner order; a receiver
reorders by name, so another order is accepted). SI units everywhere.

Lockstep (ARCHITECTURE.md co-simulation scheme): ``bus_dynamics`` owns time. At step k it publishes
``/clock`` and the strokes stamped t_k = k * step_ns; ``road_profile`` and ``ehers_units`` answer with
messages stamped with the SAME t_k (copied, never ``now()``); the bus then publishes IMU, tyre loads and
odometry stamped t_k and integrates to t_{k+1}. Every stamp is an exact integer number of nanoseconds.

Episodes: ``/bus_dynamics/start_episode`` (std_srvs/Trigger) answers the new episode id in ``message``; the
bus announces the conditions on ``/episode``; each node that needs them acknowledges on ``/episode/ready``;
``metrics`` publishes the scores, tagged with the id, on ``/metrics/episode_result``. Key/value payloads
(diagnostic_msgs/KeyValue) write floats with ``repr``: they parse back to the identical float64.
"""
from __future__ import annotations

import array
import math
import sys
from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

import numpy as np

from ehers_common.corners import CORNERS
from ehers_common.validation import ParameterError

# ---------------------------------------------------------------------------------------------- names
CLOCK = "/clock"
STROKE = "/bus_dynamics/stroke"
IMU = "/bus_dynamics/imu"
IMU_BATCH = "/bus_dynamics/imu_batch"  # batch episodes (B > 1): ehers_interfaces.batch_contract
TYRE_LOAD = "/bus_dynamics/tyre_load"
ODOMETRY = "/bus_dynamics/odom"
STEER_COMMAND = "/bus_dynamics/steer_cmd"
BUS_STATUS = "/bus_dynamics/episode_status"
ROAD = "/road_profile/road"
DAMPER_FORCE = "/ehers_units/damper_force"
GENERATOR = "/ehers_units/generator"
LOAD_RESISTANCE_COMMAND = "/ehers_units/load_resistance_cmd"
EPISODE = "/episode"
EPISODE_READY = "/episode/ready"
EPISODE_RESULT = "/metrics/episode_result"
EPISODE_FAULT = "/episode/fault"
METRICS_LIVE = "/metrics/live"
START_EPISODE_SERVICE = "/bus_dynamics/start_episode"
RESET_SERVICE = "/bus_dynamics/reset"

#: Node names (also the keys of the parameter files and of ``ehers launch --without``).
ROAD_NODE, BUS_NODE, UNITS_NODE, METRICS_NODE, OPTIMIZER_NODE = (
    "road_profile", "bus_dynamics", "ehers_units", "metrics", "optimizer")
RECORDER_NODE = "recorder"

#: History depth of the per-step topics: 30 s at 1 kHz. In lockstep the bus waits for every answer, so a
#: few messages are queued at most; in real-time mode a slower subscriber (the metrics node, a recorder)
#: may lag behind the paced bus by seconds, and a reliable keep-last queue shorter than that lag drops
#: steps (measured: 1000 was too short at 500 Hz on a loaded 2-core machine).
STEP_QOS_DEPTH = 30000
LATCHED_QOS_DEPTH = 100


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the contract: what it is, who publishes and reads it, what its fields mean."""

    name: str
    type_name: str  # ROS 2 interface name, e.g. "sensor_msgs/msg/JointState"
    publisher: str
    subscribers: tuple[str, ...]
    fields: str
    latched: bool = False  # True: RELIABLE + TRANSIENT_LOCAL (late joiners get the last messages)

    @property
    def qos_text(self) -> str:
        if self.latched:
            return f"reliable, transient local, keep last {LATCHED_QOS_DEPTH}"
        return f"reliable, volatile, keep last {STEP_QOS_DEPTH}"


TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec(CLOCK, "rosgraph_msgs/msg/Clock", BUS_NODE, (ROAD_NODE, "recorder"),
              "clock = t_k, simulation time of step k (starts at 0 each episode)"),
    TopicSpec(STROKE, "sensor_msgs/msg/JointState", BUS_NODE, (UNITS_NODE, "recorder"),
              "position = suspension stroke (compression, + wheel up vs body) m; velocity = stroke rate m/s; "
              "the paper's CmpD / CmpRD, at t_k"),
    TopicSpec(ROAD, "sensor_msgs/msg/JointState", ROAD_NODE, (BUS_NODE, "recorder"),
              "position = road elevation q_k under each wheel m; velocity = segment rate (q_{k+1}-q_k)/dt m/s"),
    TopicSpec(DAMPER_FORCE, "sensor_msgs/msg/JointState", UNITS_NODE, (BUS_NODE, "recorder"),
              "effort = damper force N (+ pushes body up / wheel down), held over [t_k, t_k+1]"),
    TopicSpec(GENERATOR, "sensor_msgs/msg/JointState", UNITS_NODE, (METRICS_NODE, "recorder"),
              "per unit, means over [t_k, t_k+1]: position = generator current A; velocity = voltage across "
              "the load V; effort = load resistance applied ohm"),
    TopicSpec(IMU, "sensor_msgs/msg/Imu", BUS_NODE, (METRICS_NODE, "recorder"),
              "passenger point, body axes (REP-103), frame_id passenger_point: linear_acceleration = specific "
              "force m/s^2 with gravity (REP-145, +9.81 on z at rest); angular_velocity = p, q, r rad/s; "
              "orientation = body attitude (Z-Y-X Euler) quaternion"),
    TopicSpec(IMU_BATCH, "sensor_msgs/msg/JointState", BUS_NODE, (METRICS_NODE, "recorder"),
              "batch episodes only (B > 1; /bus_dynamics/imu is then not sent): name = <member>/<column>, "
              "position = specific_force_x/y/z m/s^2 (REP-145, as linear_acceleration of the IMU), "
              "angular_velocity_x/y/z rad/s, roll, pitch, yaw rad, bus_status (after the step; 0 = ok) of every "
              "member, at t_k"),
    TopicSpec(TYRE_LOAD, "sensor_msgs/msg/JointState", BUS_NODE, (METRICS_NODE, "recorder"),
              "effort = tyre vertical load N (>= 0; 0 = wheel lifted)"),
    TopicSpec(ODOMETRY, "nav_msgs/msg/Odometry", BUS_NODE, ("recorder",),
              "frame odom -> base_link at the sprung CG: pose = x, y, z m and attitude; twist = body-frame "
              "velocity u, v, w m/s and p, q, r rad/s"),
    TopicSpec(STEER_COMMAND, "std_msgs/msg/Float64", "(external)", (BUS_NODE,),
              "data = road-wheel steer angle rad, |data| <= 1; latest value used (not lockstep); a value "
              "beyond the bound ends the episode (INPUT_BOUNDS)"),
    TopicSpec(LOAD_RESISTANCE_COMMAND, "std_msgs/msg/Float64MultiArray", "(external controller)", (UNITS_NODE,),
              "data = load resistance ohm, 4 values (LF, LR, RF, RR) or 1 for all; within the physical bounds "
              "(INPUT_BOUNDS) clamped to [min_load_resistance_ohm, max_load_resistance_ohm], beyond them the "
              "episode ends; applies from the next step received"),
    TopicSpec(EPISODE, "diagnostic_msgs/msg/DiagnosticStatus", BUS_NODE,
              (ROAD_NODE, UNITS_NODE, METRICS_NODE, "recorder"),
              "message = episode id; values = the episode's conditions (SI) by name, and batch = B, the buses "
              "the episode carries (1: the single-bus contract)", latched=True),
    TopicSpec(EPISODE_READY, "diagnostic_msgs/msg/DiagnosticStatus", "road_profile, ehers_units, metrics",
              (BUS_NODE,), "name = node; message = episode id it is ready for", latched=True),
    TopicSpec(BUS_STATUS, "diagnostic_msgs/msg/DiagnosticStatus", BUS_NODE, (METRICS_NODE, "clients"),
              "level OK / ERROR; message = error text; values: episode_id, state (finished/failed/aborted), "
              "steps, bus_status, late_steps, jitter_p99_s, jitter_max_s, wall_time_s, steps_per_s",
              latched=True),
    TopicSpec(METRICS_LIVE, "diagnostic_msgs/msg/DiagnosticStatus", METRICS_NODE, ("clients",),
              "running scores of the episode so far, every 1000 scored steps: values episode_id, t_s (sim time "
              "of the last step in), a_xw, a_yw, a_zw, a_v m/s^2, ENG W, mean_power_w W, energy_j J, ltr_peak"),
    TopicSpec(EPISODE_RESULT, "diagnostic_msgs/msg/DiagnosticStatus", METRICS_NODE, ("clients", OPTIMIZER_NODE),
              "level OK / ERROR; message = error text; values: episode_id, a_xw, a_yw, a_zw, a_v m/s^2, "
              "ENG W, mean_power_w W, energy_j J, ltr_peak, and the bus status values (batch B > 1: batch, and "
              "per member <m>/bus_status and, if 0, <m>/a_v, <m>/ENG, ...; a failed member has no scores); "
              "level OK only if the "
              "bus finished with bus_status 0 and every input was valid (an ERROR's values name the fault: "
              "fault_topic, fault_field, fault_corner, fault_value, fault_step)", latched=True),
    TopicSpec(EPISODE_FAULT, "diagnostic_msgs/msg/DiagnosticStatus", "ehers_units, metrics", (BUS_NODE,),
              "level ERROR; name = node; message = error text; values: episode_id, fault_topic, fault_field, "
              "fault_corner, fault_value, fault_step: a bad input seen by a node, the bus ends the episode with it",
              latched=True),
)
TOPIC_BY_NAME: dict[str, TopicSpec] = {spec.name: spec for spec in TOPICS}

#: Topics published once per lockstep step (a complete episode has exactly total_steps of each for every
#: subscriber; the outputs IMU, tyre load, odometry and generator are not built or sent while nobody
#: subscribes: :func:`has_subscribers`).
PER_STEP_TOPICS: tuple[str, ...] = (CLOCK, STROKE, ROAD, DAMPER_FORCE, GENERATOR, IMU, TYRE_LOAD, ODOMETRY)


def message_class(type_name: str):
    """The rclpy message class of ``pkg/msg/Name``."""
    import importlib

    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def qos_profile(latched: bool = False):
    """The QoS of the contract: RELIABLE always; step topics deep and volatile, state topics latched."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=LATCHED_QOS_DEPTH if latched else STEP_QOS_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def topic_qos(name: str):
    return qos_profile(TOPIC_BY_NAME[name].latched)


# --------------------------------------------------------------------------------------------- stamps
def set_stamp(stamp, time_ns: int) -> None:
    """Write an integer number of nanoseconds into a builtin_interfaces/Time in place."""
    stamp.sec, stamp.nanosec = divmod(int(time_ns), 1_000_000_000)


def ns_from_stamp(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def step_ns(step_s: float) -> int:
    """The communication step as an integer number of nanoseconds (stamps are k * step_ns exactly)."""
    return int(round(float(step_s) * 1e9))


# ------------------------------------------------------------------------------------- input bounds
@dataclass(frozen=True)
class FieldBound:
    """The documented range of one field of an input topic: a value outside it (or not finite) is a fault
    that ends the episode with an error (:func:`check_field`); each number has its reason."""

    topic: str
    field: str  # message field: position / velocity / effort (JointState), data (Float64, Float64MultiArray)
    quantity: str
    low: float
    high: float
    unit: str
    reason: str


#: Largest damper force any input may carry, N: 2.5 times the weight of the heaviest bus the model accepts
#: (BusParameters.vehicle_mass_kg <= 40 t: 392 kN). An EHERS unit's force is chamber pressure times annulus
#: area: 1 MN over the default annulus (pi/4 (0.055^2 - 0.030^2) m^2 = 1.67e-3 m^2) needs 600 MPa, far beyond
#: the pressure rating of hydraulic components (tens of MPa).
MAX_DAMPER_FORCE_N = 1.0e6
#: Load resistance, ohm: the range the ``ehers_units`` resistance limits may take (1 mohm is a short
#: circuit, 1 Mohm an open one); zero or negative is no resistor at all.
MIN_RESISTANCE_OHM, MAX_RESISTANCE_OHM = 1.0e-3, 1.0e6
#: Electrical power bound, W: the force bound times a 10 m/s stroke rate (a damper's rates stay below ~2 m/s).
_MAX_POWER_W = MAX_DAMPER_FORCE_N * 10.0

INPUT_BOUNDS: dict[tuple[str, str], FieldBound] = {(bound.topic, bound.field): bound for bound in (
    FieldBound(ROAD, "position", "road elevation", -20.0, 20.0, "m",
               "more than ten times the largest excursion of the roughest road the bench generates "
               "(ISO 8608 class H at 60 m/s: 1.8 m)"),
    FieldBound(ROAD, "velocity", "road segment rate", -1.0e5, 1.0e5, "m/s",
               "the segment rate of white-noise-like roughness grows as dt^-1/2: class H at 60 m/s and the "
               "smallest step (10 us) reaches 2.7e3 m/s; 1e5 m/s is ~40 times that"),
    FieldBound(DAMPER_FORCE, "effort", "damper force", -MAX_DAMPER_FORCE_N, MAX_DAMPER_FORCE_N, "N",
               "2.5 times the weight of the heaviest bus the model accepts (40 t); an EHERS unit would need "
               "600 MPa for it"),
    FieldBound(GENERATOR, "position", "generator current", -math.sqrt(_MAX_POWER_W / MIN_RESISTANCE_OHM),
               math.sqrt(_MAX_POWER_W / MIN_RESISTANCE_OHM), "A",
               "I^2 R <= 1e7 W (the force bound times 10 m/s) at the lowest resistance, 1 mohm"),
    FieldBound(GENERATOR, "velocity", "generator voltage", -math.sqrt(_MAX_POWER_W * MAX_RESISTANCE_OHM),
               math.sqrt(_MAX_POWER_W * MAX_RESISTANCE_OHM), "V",
               "V^2 / R <= 1e7 W (the force bound times 10 m/s) at the highest resistance, 1 Mohm"),
    FieldBound(GENERATOR, "effort", "load resistance", MIN_RESISTANCE_OHM, MAX_RESISTANCE_OHM, "ohm",
               "the range of the ehers_units resistance limits; <= 0 is no resistor"),
    FieldBound(STEER_COMMAND, "data", "road-wheel steer angle", -1.0, 1.0, "rad",
               "1 rad = 57 degrees, past the steering lock of road vehicles (the contract's limit)"),
    FieldBound(LOAD_RESISTANCE_COMMAND, "data", "load resistance command", MIN_RESISTANCE_OHM, sys.float_info.max,
               "ohm", "<= 0 is no resistor; any finite value above the node's max_load_resistance_ohm is clamped to "
               "it (an open circuit is physical)"),
)}


class InputFault(RuntimeError):
    """A bad input: a value outside its :data:`INPUT_BOUNDS`, a malformed message, a stamp that is no step,
    two messages for one step. ``values``: the fault's fields for a DiagnosticStatus (fault_topic,
    fault_field, fault_corner, fault_value, fault_step), the message names them all."""

    def __init__(self, message: str, topic: str, field: str = "", corner: str = "", value: object = "",
                 step: int | None = None) -> None:
        super().__init__(message)
        self.values = {"fault_topic": topic, "fault_field": field, "fault_corner": corner,
                       "fault_value": repr(value) if isinstance(value, float) else str(value),
                       "fault_step": "" if step is None else int(step)}


#: Arrays up to this length are checked value by value in Python (:func:`check_field`).
_SHORT = 16


def check_field(values: np.ndarray, topic: str, field: str, step: int, corners: Sequence[str] = CORNERS) -> np.ndarray:
    """``values`` (a (n,) float array of ``field`` of ``topic``, n = 4 corners or 1) if every one is finite and
    within :data:`INPUT_BOUNDS`; else raise :class:`InputFault` naming topic, field, corner, value and step.

    The hot path is Python's sum, min and max of a short array's values (a step's 4 corners: numpy's
    reductions cost more there; a NaN or inf makes the sum non-finite, and then each value is compared), two
    reductions on a long one; NaN fails every comparison; names are built only on a fault."""
    bound = INPUT_BOUNDS[(topic, field)]
    if values.size <= _SHORT:
        # a NaN or inf makes the sum non-finite (so does an overflow of it: checked one by one below)
        if values.size and math.isfinite(sum(listed := values.tolist())) and (
                bound.low <= min(listed) and max(listed) <= bound.high):
            return values
        if values.size and all(bound.low <= value <= bound.high for value in values.tolist()):
            return values
    elif values.min() >= bound.low and values.max() <= bound.high:
        return values
    if not values.size:
        raise InputFault(f"{topic}: {field} is empty at step {step}", topic, field, "", "[]", step)
    bad = int(np.flatnonzero(~((values >= bound.low) & (values <= bound.high)))[0])
    value = float(values[bad])
    corner = corners[bad] if values.size == len(corners) else "all"
    what = "is not finite" if not math.isfinite(value) else (
        f"is outside the documented bounds [{bound.low:g}, {bound.high:g}] {bound.unit} ({bound.reason})")
    raise InputFault(f"{topic}: {field} ({bound.quantity}, {bound.unit}) of corner {corner} = {value!r} at step "
                     f"{step} {what}", topic, field, corner, value, step)


def step_of_stamp(topic: str, time_ns: int, step_ns_: int, total_steps: int) -> int:
    """The step k of a message stamped ``time_ns`` (t_k = k * step_ns exactly, 0 <= k < total_steps); else
    raise :class:`InputFault` (a stamp that matches no step of the episode)."""
    k, remainder = divmod(time_ns, step_ns_)
    if remainder or not 0 <= k < total_steps:
        raise InputFault(f"{topic}: stamp t = {time_ns} ns matches no step of the episode (k * {step_ns_} ns, "
                         f"0 <= k < {total_steps}; nearest step {round(time_ns / step_ns_)})", topic, "header.stamp",
                         "", time_ns, round(time_ns / step_ns_))
    return k


def duplicate_fault(node, topic: str, step: int, other_values: bool | None) -> InputFault:
    """The fault of a second message for one step on a step topic, naming the publishers the graph shows on
    it (rclpy's message info carries no publisher id: the names come from the graph). ``other_values``:
    whether the two differ (None: the first was used and is gone)."""
    infos = node.get_publishers_info_by_topic(topic)
    publishers = sorted({f"{info.node_namespace.rstrip('/')}/{info.node_name}" for info in infos})
    count = len(infos)
    differ = {True: "with other values", False: "with the same values", None: "after the first was used"}[other_values]
    return InputFault(f"{topic}: a second message for step {step} {differ}; {count} publishers on the topic: "
                      f"{', '.join(publishers)} (one publisher per step topic is allowed)", topic, "header.stamp", "",
                      "duplicate", step)


def fault_message(node_name: str, episode_id: str, fault: InputFault):
    """The ``/episode/fault`` message of ``fault`` (level ERROR)."""
    return status_message(node_name, str(fault), {"episode_id": episode_id, **fault.values}, ok=False)


# ------------------------------------------------------------------------------- per-corner JointState
_CORNER_NAMES = list(CORNERS)


def _doubles(values, count: int) -> array.array:
    """``count`` float64 values as the array.array('d') a message's float64 sequence field stores (the
    generated setter takes it as is; a list is checked element by element), bit for bit."""
    return array.array("d", np.ascontiguousarray(values, dtype=float).reshape(count).tobytes())


def corner_joint_state(time_ns: int, position=None, velocity=None, effort=None, message=None):
    """A JointState stamped ``time_ns`` with names LF, LR, RF, RR and the given (4,) fields (float64).

    ``message``: a JointState made by an earlier call, filled again in place (a publisher reuses one
    message per topic: rclpy serialises it during ``publish``); the fields given are all replaced."""
    if message is None:
        from sensor_msgs.msg import JointState

        message = JointState()
        message.name = list(_CORNER_NAMES)
    set_stamp(message.header.stamp, time_ns)
    if position is not None:
        message.position = _doubles(position, 4)
    if velocity is not None:
        message.velocity = _doubles(velocity, 4)
    if effort is not None:
        message.effort = _doubles(effort, 4)
    return message


def corner_values(message, field_name: str, topic: str = "") -> np.ndarray:
    """Field ``position`` / ``velocity`` / ``effort`` of a per-corner JointState as (4,) in CORNERS order."""
    names = message.name
    values = np.array(getattr(message, field_name), dtype=float)
    if names == _CORNER_NAMES and values.shape == (4,):
        return values
    names = list(names)
    if sorted(names) != sorted(CORNERS) or values.shape != (4,):
        raise ParameterError(
            f"{topic or 'JointState'}: names = {names!r} with {values.size} {field_name} values; "
            f"exactly the four corners {', '.join(CORNERS)} are required"
        )
    return values[[names.index(corner) for corner in CORNERS]]


def input_corner_values(message, field_name: str, topic: str, step: int) -> np.ndarray:
    """:func:`corner_values` of an input topic, checked by :func:`check_field`: a malformed message (names,
    length) or a bad value raises :class:`InputFault`."""
    try:
        values = corner_values(message, field_name, topic)
    except ParameterError as error:
        raise InputFault(f"{error} (step {step})", topic, field_name, "", f"{len(getattr(message, field_name))} values",
                         step) from None
    return check_field(values, topic, field_name, step)


def has_subscribers(publisher) -> bool:
    """True if anyone is matched to ``publisher``: an output topic nobody reads is neither built nor sent
    (a subscriber gets every step from its match on, as with a volatile topic anyway)."""
    return publisher.get_subscription_count() > 0


# ----------------------------------------------------------------------------------- key/value payloads
def key_values(values: Mapping[str, object]) -> list:
    """diagnostic_msgs/KeyValue list; floats written with repr (they parse back to the same float64)."""
    from diagnostic_msgs.msg import KeyValue

    return [KeyValue(key=str(key), value=repr(float(value)) if isinstance(value, float) else str(value))
            for key, value in values.items()]


def values_dict(key_value_list: Iterable) -> dict[str, str]:
    return {item.key: item.value for item in key_value_list}


def is_ok(status) -> bool:
    """True if a DiagnosticStatus has level OK (``level`` is a byte: b'\\x00' in rclpy, 0 in rosbags)."""
    level = status.level
    return (level[0] if isinstance(level, (bytes, bytearray)) else int(level)) == 0


def status_message(name: str, message: str, values: Mapping[str, object], ok: bool = True):
    """A DiagnosticStatus (level OK or ERROR) carrying ``values`` by name."""
    from diagnostic_msgs.msg import DiagnosticStatus

    level = DiagnosticStatus.OK if ok else DiagnosticStatus.ERROR
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id="ehers_bench",
                            values=key_values(values))


# ------------------------------------------------------------------------------- episode conditions
#: Keys of ``/episode`` values, with the parser of each.
_CONDITION_PARSERS = {
    "speed_mps": float, "road_class": str, "duration_s": float, "warmup_s": float, "step_s": float,
    "seed": int, "road_model": str, "comfort_k_x": float, "comfort_k_y": float, "comfort_k_z": float,
}


@dataclass(frozen=True)
class EpisodeAnnouncement:
    """What ``/episode`` carries: the id, the conditions, and the bus figures the other nodes need."""

    episode_id: str
    conditions: object  # conditions.EpisodeConditions
    wheelbase_m: float
    track_m: float
    gravity_mps2: float
    realtime: bool
    #: Buses the episode carries (ehers_interfaces.batch_contract); 1 = the single-bus contract.
    batch: int = 1
    #: a route document (JSON text, docs/routes.md) the episode drives instead of the constant speed; "" none
    route: str = ""

    @property
    def step_ns(self) -> int:
        return step_ns(self.conditions.step_s)


def announcement_message(announcement: EpisodeAnnouncement):
    c = announcement.conditions
    values = {
        "episode_id": announcement.episode_id, "speed_mps": float(c.speed_mps), "road_class": c.road_class,
        "duration_s": float(c.duration_s), "warmup_s": float(c.warmup_s), "step_s": float(c.step_s),
        "seed": int(c.seed), "road_model": c.road_model, "comfort_k_x": float(c.comfort_k[0]),
        "comfort_k_y": float(c.comfort_k[1]), "comfort_k_z": float(c.comfort_k[2]),
        "total_steps": int(c.total_steps), "step_ns": step_ns(c.step_s),
        "wheelbase_m": float(announcement.wheelbase_m), "track_m": float(announcement.track_m),
        "gravity_mps2": float(announcement.gravity_mps2), "realtime": str(bool(announcement.realtime)).lower(),
        "batch": int(announcement.batch),
    }
    if announcement.route:
        values["route"] = announcement.route
    return status_message("episode", announcement.episode_id, values)


def announcement_from_message(message) -> EpisodeAnnouncement:
    """Parse ``/episode`` back into conditions (the engine's validated EpisodeConditions)."""
    from ehers_interfaces.conditions import EpisodeConditions

    values = values_dict(message.values)
    missing = [key for key in (*_CONDITION_PARSERS, "wheelbase_m", "track_m", "gravity_mps2") if key not in values]
    if missing:
        raise ParameterError(f"{EPISODE}: episode {message.message!r} lacks {', '.join(missing)}")
    parsed = {key: parse(values[key]) for key, parse in _CONDITION_PARSERS.items()}
    k = (parsed.pop("comfort_k_x"), parsed.pop("comfort_k_y"), parsed.pop("comfort_k_z"))
    conditions = EpisodeConditions(comfort_k=k, **parsed)
    return EpisodeAnnouncement(message.message, conditions, float(values["wheelbase_m"]), float(values["track_m"]),
                               float(values["gravity_mps2"]), values.get("realtime", "false") == "true",
                               _batch_of(values.get("batch", "1")), values.get("route", ""))


def _batch_of(text: str) -> int:
    from ehers_interfaces.batch_contract import check_batch

    try:
        value = int(text)
    except ValueError:
        raise ParameterError(f"{EPISODE}: batch = {text!r} is not an integer") from None
    return check_batch(value)


# ------------------------------------------------------------------------------------------- IMU, odom
def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll) (the bus model's Z-Y-X convention)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def imu_message(time_ns: int, specific_force: Sequence[float], angular_velocity: Sequence[float],
                roll: float, pitch: float, yaw: float, message=None):
    """sensor_msgs/Imu at the passenger point; ``message``: one made by an earlier call, filled in place."""
    if message is None:
        from sensor_msgs.msg import Imu

        message = Imu()
        message.header.frame_id = "passenger_point"
    set_stamp(message.header.stamp, time_ns)
    q = message.orientation
    q.x, q.y, q.z, q.w = quaternion_from_euler(float(roll), float(pitch), float(yaw))
    a, w = message.linear_acceleration, message.angular_velocity
    a.x, a.y, a.z = (float(value) for value in specific_force)
    w.x, w.y, w.z = (float(value) for value in angular_velocity)
    return message


def imu_specific_force(message) -> np.ndarray:
    a = message.linear_acceleration
    return np.array([a.x, a.y, a.z])


def odometry_message(time_ns: int, position: Sequence[float], euler: Sequence[float],
                     velocity_body: Sequence[float], angular_velocity: Sequence[float], message=None):
    """nav_msgs/Odometry odom -> base_link; ``message``: one made by an earlier call, filled in place."""
    if message is None:
        from nav_msgs.msg import Odometry

        message = Odometry()
        message.header.frame_id = "odom"
        message.child_frame_id = "base_link"
    set_stamp(message.header.stamp, time_ns)
    p, q = message.pose.pose.position, message.pose.pose.orientation
    p.x, p.y, p.z = (float(value) for value in position)
    q.x, q.y, q.z, q.w = quaternion_from_euler(*(float(value) for value in euler))
    v, w = message.twist.twist.linear, message.twist.twist.angular
    v.x, v.y, v.z = (float(value) for value in velocity_body)
    w.x, w.y, w.z = (float(value) for value in angular_velocity)
    return message


def clock_message(time_ns: int, message=None):
    """rosgraph_msgs/Clock; ``message``: one made by an earlier call, filled in place."""
    if message is None:
        from rosgraph_msgs.msg import Clock

        message = Clock()
    set_stamp(message.clock, time_ns)
    return message


def markdown_table() -> str:
    """docs/graph.md's topic table, generated from :data:`TOPICS` (one source of truth)."""
    lines = ["| topic | type | publisher | subscribers | fields (SI) | QoS |", "|---|---|---|---|---|---|"]
    for spec in TOPICS:
        lines.append(f"| `{spec.name}` | {spec.type_name} | {spec.publisher} | {', '.join(spec.subscribers)} | "
                     f"{spec.fields} | {spec.qos_text} |")
    return "\n".join(lines)


def bounds_markdown_table() -> str:
    """docs/graph.md's table of input bounds, generated from :data:`INPUT_BOUNDS` (one source of truth)."""
    lines = ["| topic | field | quantity | allowed range | why |", "|---|---|---|---|---|"]
    for bound in INPUT_BOUNDS.values():
        high = "any finite value" if bound.high == sys.float_info.max else f"{bound.high:g}"
        lines.append(f"| `{bound.topic}` | {bound.field} | {bound.quantity} | [{bound.low:g}, {high}] {bound.unit} | "
                     f"{bound.reason} |")
    return "\n".join(lines)
