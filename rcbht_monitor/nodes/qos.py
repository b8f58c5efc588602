"""The QoS profiles of the nodes' topics, and the names of QoS policies as incompatibility
events report them."""

from __future__ import annotations

from typing import Any

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)


def latched(depth: int = 1) -> QoSProfile:
    """Reliable + transient local: late joiners get the last ``depth`` messages."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def reliable(depth: int = 10000) -> QoSProfile:
    """Reliable, volatile, deep enough for a whole trial's bursts."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def wrench_qos(kind: str, depth: int) -> QoSProfile:
    """The QoS of a wrench subscription.

    Args:
        kind: ``sensor_data`` (best effort, the default for F/T streams) or ``reliable``.
        depth: the history depth.

    Raises:
        ValueError: another ``kind``.
    """
    if kind == "reliable":
        return reliable(depth)
    if kind != "sensor_data":
        raise ValueError(f"wrench_qos must be 'sensor_data' or 'reliable', got {kind!r}")
    qos = QoSProfile(history=qos_profile_sensor_data.history, depth=depth,
                     reliability=qos_profile_sensor_data.reliability,
                     durability=qos_profile_sensor_data.durability)
    return qos


QOS_FIX = {
    "RELIABILITY": " (publish it reliable; for the wrench, or subscribe with wrench_qos: "
                   "sensor_data)",
    "DURABILITY": " (a transient-local subscription needs a transient-local publisher)",
}


def qos_policy_name(kind: Any) -> str:
    """``RELIABILITY`` for the policy kind of a QoS event."""
    name = getattr(kind, "name", str(kind))
    return name.removeprefix("RMW_QOS_POLICY_")
