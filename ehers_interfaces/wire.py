"""CDR bytes of the graph's per-step messages, written and read without rclpy message objects.

rclpy publishes serialized bytes as they are (``Publisher.publish(bytes)``) and a subscription made with
``raw=True`` hands over the bytes it received, so a node that writes and reads the CDR itself skips
rclpy's conversion of a message object to and from C (the largest part of a step's CPU, BENCHMARKS.md
"ROS 2 graph"). The bytes are the standard types' (any ROS 2 tool reads the topics): the OMG CDR
encoding (XCDR version 1) that rmw_fastrtps uses, little-endian, behind the 4-byte encapsulation header
``00 01 00 00``; each primitive aligned to its size counted from the end of that header; a string is a
uint32 length (with its NUL) and its bytes with a NUL; a sequence a uint32 count and its elements.

Writers build the message once (names, frame ids, array lengths fixed) in a preallocated ``bytearray``
and then only overwrite the stamp and the numbers, through numpy views at known offsets; readers take
the numbers as read-only numpy views of the received bytes (``numpy.frombuffer``). Arrays may have any
length (a batch graph carries 4 B corners per JointState). Padding bytes are written as zero (rclpy's
own serializer leaves them uninitialised); readers accept big-endian data too (encapsulation ``00 00``).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

#: Encapsulation header of little-endian plain CDR (RTPS 2.3 10.5: CDR_LE = 0x0001, options 0).
ENCAPSULATION_LE = b"\x00\x01\x00\x00"
_HEADER_BYTES = 4
#: JointState's float64 sequences, in message order.
JOINT_FIELDS = ("position", "velocity", "effort")
#: Imu: 4 orientation, 9 covariance, 3 angular velocity, 9, 3 linear acceleration, 9 (all float64).
_IMU_DOUBLES = 37
_IMU_ORIENTATION, _IMU_ANGULAR, _IMU_LINEAR = slice(0, 4), slice(13, 16), slice(25, 28)
#: Odometry: pose (3 position, 4 orientation), 36 covariance, twist (3 linear, 3 angular), 36 covariance.
_ODOM_DOUBLES = 85
_ODOM_POSITION, _ODOM_ORIENTATION, _ODOM_LINEAR, _ODOM_ANGULAR = slice(0, 3), slice(3, 7), slice(43, 46), slice(46, 49)
_NS_PER_S = 1_000_000_000


class WireError(ValueError):
    """Bytes that are not a complete message of the expected type (truncated, a count beyond the data)."""


# ------------------------------------------------------------------------------------------- writing
class _Layout:
    """A CDR body under construction: appends primitives with their alignment and records where the
    padding bytes and the float64 blocks are."""

    def __init__(self) -> None:
        self.data = bytearray(ENCAPSULATION_LE)
        self.padding: list[int] = []

    def align(self, size: int) -> None:
        while (len(self.data) - _HEADER_BYTES) % size:
            self.padding.append(len(self.data))
            self.data.append(0)

    def uint32(self, value: int) -> int:
        self.align(4)
        offset = len(self.data)
        self.data += struct.pack("<I", value)
        return offset

    def string(self, text: str) -> None:
        encoded = text.encode() + b"\x00"
        self.uint32(len(encoded))
        self.data += encoded

    def doubles(self, count: int) -> int:
        """``count`` float64 (zeros); returns the offset of the first. No alignment for none (Fast CDR's rule)."""
        if count:
            self.align(8)
        offset = len(self.data)
        self.data += bytes(8 * count)
        return offset

    def stamp(self) -> int:
        """builtin_interfaces/Time (int32 sec, uint32 nanosec); returns its offset."""
        offset = self.uint32(0)
        self.uint32(0)
        return offset


def _views(buffer: bytearray, offset: int, count: int) -> np.ndarray:
    return np.frombuffer(buffer, dtype="<f8", count=count, offset=offset)


def _fill(view: np.ndarray | None, values, field: str) -> None:
    """``view[:] = values`` flattened (a (members, n) array member-major); a field the writer lacks is a KeyError."""
    if view is None:
        raise KeyError(field)
    try:
        view[:] = values  # (n,) or (1, n): no reshape needed
    except ValueError:
        view[:] = np.reshape(values, -1)


class _Writer:
    """What every writer shares: the buffer, its padding, the stamp, and ``bytes()`` of it."""

    _STAMP = struct.Struct("<iI")

    def __init__(self, layout: _Layout, stamp_offset: int) -> None:
        self.buffer = layout.data
        #: Offsets of the padding bytes (zero), for comparisons with other serializers.
        self.padding = tuple(layout.padding)
        self._stamp_offset = stamp_offset

    def _set_stamp(self, time_ns: int) -> None:
        time_ns = int(time_ns)
        self._STAMP.pack_into(self.buffer, self._stamp_offset, time_ns // _NS_PER_S, time_ns % _NS_PER_S)

    def __len__(self) -> int:
        return len(self.buffer)


class JointStateWriter(_Writer):
    """sensor_msgs/JointState with fixed ``names`` (any number) and ``frame_id``; the ``fields`` given
    carry one value per name, the others are empty (as a message with only ``effort`` set)."""

    def __init__(self, names: Sequence[str], fields: Sequence[str] = JOINT_FIELDS, frame_id: str = "") -> None:
        unknown = sorted(set(fields) - set(JOINT_FIELDS))
        if unknown:
            raise ValueError(f"JointState has no field {', '.join(unknown)} (fields: {', '.join(JOINT_FIELDS)})")
        layout = _Layout()
        stamp = layout.stamp()
        layout.string(frame_id)
        layout.uint32(len(names))
        for name in names:
            layout.string(name)
        offsets = {}
        for field in JOINT_FIELDS:
            count = len(names) if field in fields else 0
            layout.uint32(count)
            offsets[field] = (layout.doubles(count), count)
        super().__init__(layout, stamp)
        self.names = tuple(names)
        self._fields = {field: _views(self.buffer, offset, count) for field, (offset, count) in offsets.items()
                        if field in fields}
        self._position, self._velocity, self._effort = (self._fields.get(field) for field in JOINT_FIELDS)

    def encode(self, time_ns: int, position=None, velocity=None, effort=None) -> bytes:
        """The message stamped ``time_ns`` with the given fields (float64, one per name; a field left out
        keeps the values written last; a (members, 4) array is written member-major)."""
        self._set_stamp(time_ns)
        if position is not None:
            _fill(self._position, position, "position")
        if velocity is not None:
            _fill(self._velocity, velocity, "velocity")
        if effort is not None:
            _fill(self._effort, effort, "effort")
        return bytes(self.buffer)


class ImuWriter(_Writer):
    """sensor_msgs/Imu with a fixed ``frame_id``; the covariances stay zero (unknown, as a default Imu)."""

    def __init__(self, frame_id: str) -> None:
        layout = _Layout()
        stamp = layout.stamp()
        layout.string(frame_id)
        offset = layout.doubles(_IMU_DOUBLES)
        super().__init__(layout, stamp)
        self._values = _views(self.buffer, offset, _IMU_DOUBLES)
        self._parts = (self._values[_IMU_ORIENTATION], self._values[_IMU_ANGULAR], self._values[_IMU_LINEAR])

    def encode(self, time_ns: int, orientation_xyzw, angular_velocity, linear_acceleration) -> bytes:
        self._set_stamp(time_ns)
        orientation, angular, linear = self._parts
        orientation[:] = orientation_xyzw
        angular[:] = angular_velocity
        linear[:] = linear_acceleration
        return bytes(self.buffer)


class OdometryWriter(_Writer):
    """nav_msgs/Odometry ``frame_id`` -> ``child_frame_id``; the covariances stay zero."""

    def __init__(self, frame_id: str, child_frame_id: str) -> None:
        layout = _Layout()
        stamp = layout.stamp()
        layout.string(frame_id)
        layout.string(child_frame_id)
        offset = layout.doubles(_ODOM_DOUBLES)
        super().__init__(layout, stamp)
        self._values = _views(self.buffer, offset, _ODOM_DOUBLES)

    def encode(self, time_ns: int, position, orientation_xyzw, linear_velocity, angular_velocity) -> bytes:
        self._set_stamp(time_ns)
        values = self._values
        values[_ODOM_POSITION] = position
        values[_ODOM_ORIENTATION] = orientation_xyzw
        values[_ODOM_LINEAR] = linear_velocity
        values[_ODOM_ANGULAR] = angular_velocity
        return bytes(self.buffer)


class ClockWriter(_Writer):
    """rosgraph_msgs/Clock."""

    def __init__(self) -> None:
        layout = _Layout()
        super().__init__(layout, layout.stamp())

    def encode(self, time_ns: int) -> bytes:
        self._set_stamp(time_ns)
        return bytes(self.buffer)


class Float64MultiArrayWriter(_Writer):
    """std_msgs/Float64MultiArray of ``count`` values with an empty layout (no dimensions, offset 0)."""

    def __init__(self, count: int) -> None:
        layout = _Layout()
        layout.uint32(0)  # layout.dim: none
        layout.uint32(0)  # layout.data_offset
        layout.uint32(count)
        offset = layout.doubles(count)
        super().__init__(layout, -1)
        self._values = _views(self.buffer, offset, count)

    def encode(self, values) -> bytes:
        self._values[:] = values
        return bytes(self.buffer)


def encode_float64(value: float) -> bytes:
    """std_msgs/Float64."""
    return ENCAPSULATION_LE + struct.pack("<d", value)


# ------------------------------------------------------------------------------------------- reading
class _Reader:
    """A cursor over received CDR bytes: the byte order from the encapsulation, aligned primitives."""

    __slots__ = ("data", "offset", "order", "type_name")

    def __init__(self, data: bytes, type_name: str) -> None:
        if len(data) < _HEADER_BYTES or data[0] != 0 or data[1] not in (0, 1):
            raise WireError(f"{type_name}: {len(data)} bytes with encapsulation {bytes(data[:4]).hex(' ')!r} are "
                            "not plain CDR (00 00 or 00 01 expected)")
        self.data, self.offset, self.type_name = data, _HEADER_BYTES, type_name
        self.order = "<" if data[1] == 1 else ">"

    def _align(self, size: int) -> None:
        self.offset += -(self.offset - _HEADER_BYTES) % size

    def _short(self, what: str) -> WireError:
        return WireError(f"{self.type_name}: {len(self.data)} bytes end inside {what} (offset {self.offset})")

    def uint32(self, what: str) -> int:
        self._align(4)
        if self.offset + 4 > len(self.data):
            raise self._short(what)
        (value,) = struct.unpack_from(self.order + "I", self.data, self.offset)
        self.offset += 4
        return value

    def stamp_ns(self) -> int:
        self._align(4)
        if self.offset + 8 > len(self.data):
            raise self._short("the stamp")
        sec, nanosec = struct.unpack_from(self.order + "iI", self.data, self.offset)
        self.offset += 8
        return sec * _NS_PER_S + nanosec

    def string(self, what: str) -> str:
        length = self.uint32(what)
        end = self.offset + length
        if length == 0 or end > len(self.data) or self.data[end - 1] != 0:
            raise self._short(what)
        try:
            text = self.data[self.offset:end - 1].decode()
        except UnicodeDecodeError:
            raise WireError(f"{self.type_name}: {what} is not UTF-8 (offset {self.offset})") from None
        self.offset = end
        return text

    def doubles(self, count: int, what: str) -> np.ndarray:
        """``count`` float64 at the cursor as a read-only view of the bytes (native order if big-endian)."""
        if count:
            self._align(8)
        end = self.offset + 8 * count
        if end > len(self.data):
            raise self._short(what)
        values = np.frombuffer(self.data, dtype=self.order + "f8", count=count, offset=self.offset)
        self.offset = end
        return values if self.order == "<" else values.astype(float)

    def sequence(self, what: str) -> np.ndarray:
        return self.doubles(self.uint32(f"the length of {what}"), what)


_STAMP_LE = struct.Struct("<iI")


def stamp_ns(data: bytes) -> int:
    """header.stamp (or Clock's clock), ns, of a message that starts with one: JointState, Imu, Odometry, Clock."""
    if data[:2] == b"\x00\x01" and len(data) >= 12:
        sec, nanosec = _STAMP_LE.unpack_from(data, 4)
        return sec * _NS_PER_S + nanosec
    return _Reader(data, "message").stamp_ns()


class JointStateView(NamedTuple):
    """A received JointState: the stamp in ns, the names, and the three fields as float64 arrays."""

    stamp_ns: int
    frame_id: str
    name: list
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass(frozen=True, eq=False)
class _JointLayout:
    """Where a little-endian JointState's parts are, once parsed: a message of the same length, the same
    frame id and names and the same counts has its numbers at the same places."""

    length: int
    head: bytes  # data[4:head_end]: stamp excluded below, frame_id and the names
    counts: struct.Struct  # the three counts at their offsets
    count_values: tuple
    first: int  # offset of the first float64 (8-aligned in the body, as every block after it)
    slices: tuple  # per field, its slice of the float64 from ``first``
    frame_id: str
    names: tuple
    head_end: int  # 12 + len(head)

    def plan(self, names: tuple, fields: tuple) -> tuple | None:
        """The slices of ``fields`` if this layout has exactly ``names`` and one value per name in each."""
        if self.names != tuple(names):
            return None
        indices = [JOINT_FIELDS.index(field) for field in fields]
        if any(self.count_values[index] != len(names) for index in indices):
            return None
        return tuple(self.slices[index] for index in indices)


class JointStateReader:
    """Reads JointState bytes. The layout of the last message is kept: a message laid out the same (the
    usual case: one publisher, fixed names) is read with one comparison and one view, not field by field."""

    def __init__(self) -> None:
        self._layout: _JointLayout | None = None
        self._plans: dict = {}  # (layout, names, fields) -> the fields' slices, or None: not those names

    def _same_layout(self, data: bytes) -> _JointLayout | None:
        layout = self._layout
        if (layout is not None and len(data) == layout.length and data[12:layout.head_end] == layout.head
                and layout.counts.unpack_from(data) == layout.count_values and data[:2] == b"\x00\x01"):
            return layout
        return None

    def decode(self, data: bytes) -> JointStateView:
        layout = self._same_layout(data)
        if layout is not None:
            sec, nanosec = _STAMP_LE.unpack_from(data, 4)
            values = np.frombuffer(data, dtype="<f8", offset=layout.first, count=(len(data) - layout.first) // 8)
            position, velocity, effort = (values[part] for part in layout.slices)
            return JointStateView(sec * _NS_PER_S + nanosec, layout.frame_id, list(layout.names), position, velocity,
                                  effort)
        view, layout = self._parse(data)
        if layout is not None:
            self._layout = layout
        return view

    def fields(self, data: bytes, names: tuple, fields: tuple) -> tuple | None:
        """``(stamp ns, field, field, ...)`` of a little-endian JointState whose names are exactly ``names`` (in
        that order) with one value per name in each of ``fields`` (read-only float64 views), or None if the
        message is not so (other names or order, another count, big-endian): :meth:`decode` it and read it
        by name. A malformed message raises WireError as :meth:`decode` does."""
        layout = self._same_layout(data)
        if layout is None:
            _, layout = self._parse(data)
            if layout is None:
                return None
            self._layout = layout
        key = (layout, names, fields)
        plan = self._plans.get(key, False)
        if plan is False:
            if len(self._plans) > 64:  # layouts of the past (a publisher that changes its names)
                self._plans.clear()
            plan = self._plans[key] = layout.plan(names, fields)
        if plan is None:
            return None
        sec, nanosec = _STAMP_LE.unpack_from(data, 4)
        values = np.frombuffer(data, dtype="<f8", offset=layout.first, count=(len(data) - layout.first) // 8)
        return (sec * _NS_PER_S + nanosec, *(values[part] for part in plan))

    @staticmethod
    def _parse(data: bytes) -> tuple[JointStateView, _JointLayout | None]:
        reader = _Reader(data, "sensor_msgs/JointState")
        time_ns = reader.stamp_ns()
        frame_id = reader.string("header.frame_id")
        names = [reader.string("name") for _ in range(reader.uint32("the length of name"))]
        head_end = reader.offset
        count_offsets, starts, fields = [], [], []
        for field in JOINT_FIELDS:
            count = reader.uint32(f"the length of {field}")
            count_offsets.append(reader.offset - 4)
            fields.append(reader.doubles(count, field))
            starts.append(reader.offset - 8 * count)
        view = JointStateView(time_ns, frame_id, names, *fields)
        if reader.order != "<" or reader.offset != len(data):  # big-endian, or trailing bytes: no fast path
            return view, None
        first = min([start for start, values in zip(starts, fields) if values.size], default=len(data))
        if (first - _HEADER_BYTES) % 8:
            return view, None
        slices = tuple(slice((start - first) // 8, (start - first) // 8 + values.size) if values.size else slice(0, 0)
                       for start, values in zip(starts, fields))
        counts = struct.Struct("<" + "".join(f"{offset - previous}xI" for previous, offset in
                                             zip([0, count_offsets[0] + 4, count_offsets[1] + 4], count_offsets)))
        layout = _JointLayout(len(data), bytes(data[12:head_end]), counts, tuple(values.size for values in fields),
                              first, slices, frame_id, tuple(names), head_end)
        return view, layout


class ImuView(NamedTuple):
    """A received Imu: the stamp in ns, the frame, and the three vectors as float64 arrays."""

    stamp_ns: int
    frame_id: str
    orientation: np.ndarray  # x, y, z, w
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray


#: The layout of the last little-endian Imu decoded: (length, its bytes from offset 12 to the frame id's end,
#: where that is, the frame id, offset of the first float64); a message of the same length and frame id has its
#: numbers there.
_imu_layout: tuple = (-1, b"", 0, "", 0)


def decode_imu(data: bytes) -> ImuView:
    """A received sensor_msgs/Imu (the three vectors as views; covariances not read)."""
    global _imu_layout
    length, head, head_end, frame_id, first = _imu_layout
    if len(data) == length and data[12:head_end] == head and data[:2] == b"\x00\x01":
        sec, nanosec = _STAMP_LE.unpack_from(data, 4)
        values = np.frombuffer(data, dtype="<f8", count=_IMU_DOUBLES, offset=first)
        return ImuView(sec * _NS_PER_S + nanosec, frame_id, values[_IMU_ORIENTATION], values[_IMU_ANGULAR],
                       values[_IMU_LINEAR])
    reader = _Reader(data, "sensor_msgs/Imu")
    time_ns = reader.stamp_ns()
    frame_id = reader.string("header.frame_id")
    head_end = reader.offset
    values = reader.doubles(_IMU_DOUBLES, "the orientation, rates and accelerations")
    if reader.order == "<" and reader.offset == len(data):  # the fast path for the next one (padding not compared)
        first = reader.offset - 8 * _IMU_DOUBLES
        _imu_layout = (len(data), bytes(data[12:head_end]), head_end, frame_id, first)
    return ImuView(time_ns, frame_id, values[_IMU_ORIENTATION], values[_IMU_ANGULAR], values[_IMU_LINEAR])


def decode_float64(data: bytes) -> float:
    """A received std_msgs/Float64."""
    return float(_Reader(data, "std_msgs/Float64").doubles(1, "data")[0])


def decode_float64_multi_array(data: bytes) -> np.ndarray:
    """``data`` of a received std_msgs/Float64MultiArray (the layout's dimensions are read past)."""
    reader = _Reader(data, "std_msgs/Float64MultiArray")
    for _ in range(reader.uint32("the length of layout.dim")):
        reader.string("layout.dim.label")
        reader.uint32("layout.dim.size")
        reader.uint32("layout.dim.stride")
    reader.uint32("layout.data_offset")
    return reader.sequence("data")
