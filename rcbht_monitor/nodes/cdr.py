"""geometry_msgs/msg/WrenchStamped read straight from its CDR bytes.

The segmenter subscribes the wrench topic with ``raw=True`` and reads each sample here:
rclpy's own deserialisation builds eight Python message objects per sample, about eight
times the cost of taking the bytes (docs/performance.md), which at 1 kHz is most of the
segmenter's CPU. The layout is fixed by the message definition (Header: stamp sec int32,
nanosec uint32, frame_id string; Wrench: force and torque, three float64 each);
``test/nodes/test_cdr.py`` pins this reader against rclpy's ``deserialize_message``.
"""

from __future__ import annotations

import struct

_LE, _BE = b"\x00\x01", b"\x00\x00"  # encapsulation kinds: CDR little / big endian
_HEAD = {_LE: struct.Struct("<iII"), _BE: struct.Struct(">iII")}
_SIX = {_LE: struct.Struct("<6d"), _BE: struct.Struct(">6d")}


class CdrError(ValueError):
    """Bytes that are not a serialised WrenchStamped."""


def wrench_from_cdr(data: bytes) -> tuple[int, list[float]]:
    """``(stamp in ns, [Fx, Fy, Fz, Mx, My, Mz])`` of a serialised WrenchStamped.

    Raises:
        CdrError: an unknown encapsulation, or bytes too short for their lengths.
    """
    kind = bytes(data[:2])
    head = _HEAD.get(kind)
    if head is None:
        raise CdrError(f"not CDR (encapsulation {kind!r})")
    try:
        sec, nanosec, n = head.unpack_from(data, 4)
        # frame_id: n bytes (with its NUL) from offset 16; the doubles align to 8 from the
        # end of the 4-byte encapsulation header
        off = 4 + ((12 + n + 7) & ~7)
        values = _SIX[kind].unpack_from(data, off)
    except struct.error as exc:
        raise CdrError(f"truncated WrenchStamped ({len(data)} bytes: {exc})") from None
    return sec * 1_000_000_000 + nanosec, list(values)
