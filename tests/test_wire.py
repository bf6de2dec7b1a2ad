"""The CDR codec of the per-step messages (ehers_interfaces.wire) against rclpy's own serializer.

rclpy's ``serialize_message`` leaves alignment padding uninitialised (it shows heap garbage) and returns its
size estimate, up to 8 bytes past the message's end; so each byte is compared except the padding bytes
(which the writer sets to zero) and the estimate's tail, and rclpy's deserializer must read our bytes
back to the same message (any ROS 2 tool reads the topics)."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest

pytest.importorskip("rclpy")
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from ehers_interfaces import wire  # noqa: E402

#: Stamps: zero, one step, a stamp with both parts, the largest nanosecond part.
STAMPS_NS = (0, 1_000_000, 21_999_000_000, 3 * 1_000_000_000 + 999_999_999)


def _same_bytes(ours: bytes, writer, reference: bytes) -> None:
    """Every byte of ``ours`` equals rclpy's, except the padding bytes (zero in ours); rclpy's serialized
    length is at most 8 bytes more (its size estimate)."""
    assert bytes(ours[:4]) == wire.ENCAPSULATION_LE == reference[:4]
    assert len(ours) <= len(reference) <= len(ours) + 8
    padding = set(writer.padding)
    differing = [index for index in range(len(ours)) if ours[index] != reference[index]]
    assert set(differing) <= padding, f"bytes {differing} differ; padding at {sorted(padding)}"
    assert all(ours[index] == 0 for index in padding)


def _joint_names(count: int) -> list[str]:
    corners = ("LF", "LR", "RF", "RR")
    if count == 4:
        return list(corners)
    return [f"{index // 4}/{corners[index % 4]}" for index in range(count)]


@pytest.mark.parametrize("count", [0, 1, 4, 5, 8, 12, 80])
@pytest.mark.parametrize("fields", [wire.JOINT_FIELDS, ("effort",), ("position", "velocity")])
@pytest.mark.parametrize("frame_id", ["", "base_link"])
def test_joint_state_bytes_are_rclpys(count, fields, frame_id):
    from sensor_msgs.msg import JointState

    names = _joint_names(count)
    writer = wire.JointStateWriter(names, fields, frame_id)
    rng = np.random.default_rng(count)
    reader = wire.JointStateReader()
    for time_ns in STAMPS_NS:
        values = {field: rng.normal(size=count) * 10.0 ** rng.integers(-300, 300, size=count) for field in fields}
        ours = writer.encode(time_ns, **values)
        message = JointState(name=names, **{field: values[field].tolist() for field in fields})
        message.header.frame_id = frame_id
        message.header.stamp.sec, message.header.stamp.nanosec = divmod(time_ns, 1_000_000_000)
        reference = serialize_message(message)
        _same_bytes(ours, writer, reference)
        assert deserialize_message(ours, JointState) == message
        for data in (ours, reference):  # the reader on ours and on rclpy's bytes
            view = reader.decode(data)
            assert view.stamp_ns == time_ns and view.name == names and view.frame_id == frame_id
            for field in wire.JOINT_FIELDS:
                expected = values.get(field, np.zeros(0))
                assert np.array_equal(getattr(view, field), expected)  # bit for bit (no NaN drawn)


def test_joint_state_reader_follows_a_change_of_names_and_reads_big_endian():
    reader = wire.JointStateReader()
    first = wire.JointStateWriter(["LF", "LR", "RF", "RR"], ("effort",)).encode(5, effort=[1.0, 2.0, 3.0, 4.0])
    assert reader.decode(first).name == ["LF", "LR", "RF", "RR"]
    # same byte length of names, other names: the cached block must not match
    second = wire.JointStateWriter(["RR", "RF", "LR", "LF"], ("effort",)).encode(5, effort=[4.0, 3.0, 2.0, 1.0])
    view = reader.decode(second)
    assert view.name == ["RR", "RF", "LR", "LF"] and view.effort.tolist() == [4.0, 3.0, 2.0, 1.0]
    # the same names and length, other counts (position only, then effort only): read by its own counts
    only_position = wire.JointStateWriter(["LF", "LR", "RF", "RR"], ("position",)).encode(6, position=[1.0] * 4)
    only_effort = wire.JointStateWriter(["LF", "LR", "RF", "RR"], ("effort",)).encode(6, effort=[2.0] * 4)
    assert len(only_position) == len(only_effort)
    for _ in range(2):
        assert reader.decode(only_position).position.tolist() == [1.0] * 4
        view = reader.decode(only_effort)
        assert view.position.size == 0 and view.velocity.size == 0 and view.effort.tolist() == [2.0] * 4
    # big-endian CDR (encapsulation 00 00) of JointState(name=["LF"], effort=[-2.5]) stamped 1 s + 7 ns
    big = (b"\x00\x00\x00\x00" + struct.pack(">iI", 1, 7) + struct.pack(">I", 1) + b"\x00\x00\x00\x00"
           + struct.pack(">I", 1) + struct.pack(">I", 3) + b"LF\x00\x00" + struct.pack(">II", 0, 0)
           + struct.pack(">I", 1) + struct.pack(">d", -2.5))  # effort at body offset 40: aligned already
    view = reader.decode(big)
    assert view.stamp_ns == 1_000_000_007 and view.name == ["LF"] and view.effort.tolist() == [-2.5]
    assert view.position.size == view.velocity.size == 0


@pytest.mark.parametrize("cut", [0, 3, 4, 11, 20, 40, -1])
def test_truncated_joint_state_is_a_wire_error(cut):
    data = wire.JointStateWriter(["LF", "LR", "RF", "RR"]).encode(1, [1.0] * 4, [2.0] * 4, [3.0] * 4)
    with pytest.raises(wire.WireError, match="JointState|plain CDR"):
        wire.JointStateReader().decode(data[:cut])


def test_a_count_beyond_the_data_is_a_wire_error():
    data = bytearray(wire.JointStateWriter(["LF"], ("effort",)).encode(1, effort=[1.0]))
    count_offset = len(data) - 8 - 4  # effort's count (body offset 36), then the value at 40 (aligned)
    assert struct.unpack_from("<I", data, count_offset)[0] == 1
    struct.pack_into("<I", data, count_offset, 10 ** 6)
    with pytest.raises(wire.WireError, match="ends inside effort|end inside effort"):
        wire.JointStateReader().decode(bytes(data))


@pytest.mark.parametrize("frame_id", ["", "passenger_point", "abc"])
def test_imu_bytes_are_rclpys(frame_id):
    from sensor_msgs.msg import Imu

    writer = wire.ImuWriter(frame_id)
    for time_ns in STAMPS_NS:
        orientation, rates, force = (0.1, -0.2, 0.3, math.sqrt(1 - 0.14)), (1e-3, -2e-3, 3.5), (0.25, -1.5, 9.81)
        ours = writer.encode(time_ns, orientation, rates, force)
        message = Imu()
        message.header.frame_id = frame_id
        message.header.stamp.sec, message.header.stamp.nanosec = divmod(time_ns, 1_000_000_000)
        q, w, a = message.orientation, message.angular_velocity, message.linear_acceleration
        q.x, q.y, q.z, q.w = orientation
        w.x, w.y, w.z = rates
        a.x, a.y, a.z = force
        reference = serialize_message(message)
        _same_bytes(ours, writer, reference)
        assert deserialize_message(ours, Imu) == message
        for data in (ours, reference):
            view = wire.decode_imu(data)
            assert view.stamp_ns == time_ns and view.frame_id == frame_id
            assert view.orientation.tolist() == list(orientation)
            assert view.angular_velocity.tolist() == list(rates) and view.linear_acceleration.tolist() == list(force)


@pytest.mark.parametrize("frames", [("odom", "base_link"), ("", ""), ("a", "bcdef")])
def test_odometry_bytes_are_rclpys(frames):
    from nav_msgs.msg import Odometry

    writer = wire.OdometryWriter(*frames)
    position, orientation, linear, angular = (12.5, -0.25, 1.1), (0.0, 0.1, 0.0, math.sqrt(0.99)), (19.4, 0.1, -0.02), (0.01, 0.02, -0.03)
    for time_ns in STAMPS_NS:
        ours = writer.encode(time_ns, position, orientation, linear, angular)
        message = Odometry(child_frame_id=frames[1])
        message.header.frame_id = frames[0]
        message.header.stamp.sec, message.header.stamp.nanosec = divmod(time_ns, 1_000_000_000)
        p, q = message.pose.pose.position, message.pose.pose.orientation
        p.x, p.y, p.z = position
        q.x, q.y, q.z, q.w = orientation
        v, w = message.twist.twist.linear, message.twist.twist.angular
        v.x, v.y, v.z = linear
        w.x, w.y, w.z = angular
        _same_bytes(ours, writer, serialize_message(message))
        assert deserialize_message(ours, Odometry) == message
        assert wire.stamp_ns(ours) == time_ns


def test_clock_and_float64_bytes_are_rclpys():
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64

    writer = wire.ClockWriter()
    for time_ns in STAMPS_NS:
        message = Clock()
        message.clock.sec, message.clock.nanosec = divmod(time_ns, 1_000_000_000)
        ours = writer.encode(time_ns)
        _same_bytes(ours, writer, serialize_message(message))
        assert wire.stamp_ns(ours) == wire.stamp_ns(serialize_message(message)) == time_ns
    for value in (0.0, -0.35, 1.0, math.pi):
        reference = serialize_message(Float64(data=value))
        assert wire.encode_float64(value) == reference[:12] and len(reference) <= 12 + 8
        assert wire.decode_float64(reference) == value
        assert deserialize_message(wire.encode_float64(value), Float64).data == value


@pytest.mark.parametrize("count", [0, 1, 4, 9])
def test_float64_multi_array_bytes_are_rclpys(count):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    values = np.linspace(1.0, 60.0, count)
    writer = wire.Float64MultiArrayWriter(count)
    ours = writer.encode(values)
    message = Float64MultiArray(data=values.tolist())
    _same_bytes(ours, writer, serialize_message(message))
    assert deserialize_message(ours, Float64MultiArray) == message
    assert wire.decode_float64_multi_array(ours).tolist() == values.tolist()
    # a layout with dimensions (another controller may fill it) is read past
    message.layout.dim = [MultiArrayDimension(label="corner", size=count, stride=count),
                          MultiArrayDimension(label="x", size=1, stride=1)]
    message.layout.data_offset = 0
    assert wire.decode_float64_multi_array(serialize_message(message)).tolist() == values.tolist()


def test_the_examples_cdr_helper_reads_and_writes_rclpys_bytes():
    """examples/joint_state_cdr.py (standalone, for the rig and the controller) against rclpy."""
    import sys
    from pathlib import Path

    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
    try:
        import joint_state_cdr
    finally:
        sys.path.pop(0)
    for count, frame_id in ((4, ""), (1, "x"), (8, "base_link"), (0, "")):
        names = _joint_names(count)
        stroke = wire.JointStateWriter(names, ("position", "velocity"), frame_id).encode(
            21_999_000_000, position=np.arange(count) * 1e-3, velocity=np.arange(count) - 1.5)
        head, read_names, position, velocity, effort = joint_state_cdr.read_joint_state(stroke)
        assert read_names == names and list(velocity) == (np.arange(count) - 1.5).tolist() and effort == ()
        answer = joint_state_cdr.joint_state_bytes(head, effort=[2.5 * value for value in velocity])
        message = deserialize_message(answer, JointState)
        assert (message.header.stamp.sec, message.header.stamp.nanosec) == (21, 999_000_000)
        assert message.header.frame_id == frame_id and list(message.name) == names
        assert list(message.effort) == [2.5 * value for value in velocity] and not message.position
        expected = JointState(name=names, effort=[2.5 * value for value in velocity])
        expected.header.frame_id, expected.header.stamp = frame_id, message.header.stamp
        assert message == expected
    for values in ([], [5.0], [5.0, 60.0, 60.0, 5.0]):
        data = joint_state_cdr.float64_array_bytes(values)
        assert list(deserialize_message(data, Float64MultiArray).data) == values
        assert wire.decode_float64_multi_array(data).tolist() == values
        message = Float64MultiArray(data=values)
        message.layout.dim = [MultiArrayDimension(label="corner", size=len(values), stride=len(values))]
        assert list(joint_state_cdr.read_float64_array(serialize_message(message))) == values


def test_fields_reads_the_expected_names_as_views_and_anything_else_as_none():
    """``JointStateReader.fields``: the stamp and the asked fields of a message with exactly the expected names
    in order; None (read it by name) for other names or order, a field without one value per name, big-endian."""
    corners = ("LF", "LR", "RF", "RR")
    reader = wire.JointStateReader()
    writer = wire.JointStateWriter(corners, ("position", "velocity"))
    for time_ns, offset in zip(STAMPS_NS, (0.0, 1.5, -2.25, 1e300)):  # the first parses, the others take the cache
        position, velocity = np.arange(4.0) + offset, -np.arange(4.0) - offset
        stamp, got_position, got_velocity = reader.fields(writer.encode(time_ns, position, velocity), corners,
                                                          ("position", "velocity"))
        assert stamp == time_ns and got_position.tolist() == position.tolist()
        assert got_velocity.tolist() == velocity.tolist() and not got_position.flags.writeable
    data = writer.encode(7, [1.0] * 4, [2.0] * 4)
    assert reader.fields(data, corners, ("effort",)) is None  # effort is empty
    assert reader.fields(data, ("LF", "RF", "LR", "RR"), ("position",)) is None  # another order: by name
    reordered = wire.JointStateWriter(("RR", "RF", "LR", "LF"), ("position",)).encode(7, position=[4.0, 3.0, 2.0, 1.0])
    assert reader.fields(reordered, corners, ("position",)) is None
    assert reader.decode(reordered).position.tolist() == [4.0, 3.0, 2.0, 1.0]
    assert reader.fields(data, corners, ("velocity",))[1].tolist() == [2.0] * 4  # back to the first layout
    big = (b"\x00\x00\x00\x00" + struct.pack(">iI", 1, 7) + struct.pack(">I", 1) + b"\x00\x00\x00\x00"
           + struct.pack(">I", 1) + struct.pack(">I", 3) + b"LF\x00\x00" + struct.pack(">II", 0, 0)
           + struct.pack(">I", 1) + struct.pack(">d", -2.5))
    assert reader.fields(big, ("LF",), ("effort",)) is None
    with pytest.raises(wire.WireError, match="JointState"):
        reader.fields(data[:-3], corners, ("position",))
    names = tuple(_joint_names(8))  # a batch of two buses: member-major, a (2, 4) array written flat
    batch = wire.JointStateWriter(names, ("effort",))
    forces = np.arange(8.0).reshape(2, 4)
    assert batch.encode(3, effort=forces) == batch.encode(3, effort=forces.reshape(-1))
    assert reader.fields(batch.encode(3, effort=forces), names, ("effort",))[1].tolist() == list(range(8))
    with pytest.raises(ValueError):
        batch.encode(3, effort=np.arange(4.0))


def test_imu_reader_does_not_take_another_frame_for_the_last_one():
    """decode_imu keeps the last message's layout: a frame id of the same length is not mistaken for it."""
    for frame_id in ("abc", "abd", "abc"):
        data = wire.ImuWriter(frame_id).encode(5, (0.0, 0.0, 0.0, 1.0), (1.0, 2.0, 3.0), (4.0, 5.0, 6.0))
        for _ in range(2):
            view = wire.decode_imu(data)
            assert view.frame_id == frame_id and view.linear_acceleration.tolist() == [4.0, 5.0, 6.0]
