"""The segmenter's WrenchStamped reader equals rclpy's deserialisation, for any frame id."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("rclpy")

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from rcbht_monitor.nodes.cdr import CdrError, wrench_from_cdr  # noqa: E402

_F = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None)
@given(sec=st.integers(-2**31, 2**31 - 1), nanosec=st.integers(0, 2**32 - 1),
       frame=st.text(max_size=40), values=st.lists(_F, min_size=6, max_size=6))
def test_reads_what_rclpy_deserialises(sec, nanosec, frame, values):
    msg = WrenchStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.header.frame_id = frame
    f, m = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z, m.x, m.y, m.z = values
    data = serialize_message(msg)
    back = deserialize_message(data, WrenchStamped)
    stamp, got = wrench_from_cdr(data)
    assert stamp == back.header.stamp.sec * 10**9 + back.header.stamp.nanosec
    want = [back.wrench.force.x, back.wrench.force.y, back.wrench.force.z,
            back.wrench.torque.x, back.wrench.torque.y, back.wrench.torque.z]
    assert all(a == b or (math.isnan(a) and math.isnan(b)) for a, b in zip(got, want))


@pytest.mark.parametrize("data", [b"", b"\x00\x01", b"\x00\x01\x00\x00" + b"\x01" * 10,
                                  b"\x07\x07\x00\x00" + b"\x00" * 80,
                                  b"\x00\x01\x00\x00" + b"\x00" * 8 + b"\xff\xff\xff\x7f"])
def test_refuses_what_is_not_a_wrench(data):
    with pytest.raises(CdrError):
        wrench_from_cdr(data)
