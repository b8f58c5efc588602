"""Shared pieces of the rclpy nodes: QoS profiles, JSON strings, clean SIGINT/SIGTERM exit."""

from __future__ import annotations

import gc
import json
import signal
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

TOPICS = {
    "wrench": "wrench",
    "state": "controller_state",
    "trial": "rcbht/trial",
    "primitives": "rcbht/primitives",
    "composites": "rcbht/composites",
    "behaviors": "rcbht/behaviors",
    "summary": "rcbht/state_summary",
    "prefix": "rcbht/prefix",
    "p_failure": "rcbht/p_failure",
    "verdict": "rcbht/verdict",
    "alarm": "rcbht/failure_alarm",
    "diagnostics": "/diagnostics",
}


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
    """``sensor_data`` (best effort, the default for F/T streams) or ``reliable``."""
    if kind == "reliable":
        return reliable(depth)
    if kind != "sensor_data":
        raise ValueError(f"wrench_qos must be 'sensor_data' or 'reliable', got {kind!r}")
    qos = QoSProfile(history=qos_profile_sensor_data.history, depth=depth,
                     reliability=qos_profile_sensor_data.reliability,
                     durability=qos_profile_sensor_data.durability)
    return qos


def to_json(data: dict[str, Any]) -> String:
    return String(data=json.dumps(data, allow_nan=True))


def from_json(msg: String) -> dict[str, Any]:
    return json.loads(msg.data)


def declare(node: Node, params: dict[str, Any]) -> dict[str, Any]:
    """Declare parameters with defaults; return their values."""
    return {name: node.declare_parameter(name, default).value for name, default in params.items()}


def stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


EXECUTORS = ("events", "single")
GC_THRESHOLD = (50_000, 20, 100)  # a layer rebuild allocates tens of thousands of objects


def quiet_gc() -> None:
    """Keep the cyclic garbage collector out of the message path: what exists after start-up
    (the model, rclpy) is frozen out of every collection, and young collections come less
    often (the layers allocate many short-lived objects and free them by reference count)."""
    gc.collect()
    gc.freeze()
    gc.set_threshold(*GC_THRESHOLD)


def make_executor(nodes: Sequence[Node], context=None):
    """The executor the nodes' ``executor`` parameters ask for: ``events`` (rclpy's C++
    events executor: a third less CPU than the single-threaded one at 1 kHz, see the README)
    only when every node asks for it, else ``single``; ``single`` where rclpy has no events
    executor (older Jazzy)."""
    kinds = {str(n.get_parameter("executor").value) for n in nodes if n.has_parameter("executor")}
    bad = kinds - set(EXECUTORS)
    if bad:
        raise ValueError(f"parameter 'executor' must be one of {EXECUTORS}, got {sorted(bad)}")
    if kinds == {"events"}:
        events = events_executor()
        if events is None:
            nodes[0].get_logger().warning("this rclpy has no events executor: single-threaded")
        else:
            return events(context=context)
    return SingleThreadedExecutor(context=context)


def events_executor():
    """rclpy's events executor class, or None where this rclpy has none."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        return None
    return EventsExecutor


def run(make_nodes: Callable[[], Sequence[Node]], args: list[str] | None = None,
        until: Callable[[], bool] | None = None) -> int:
    """Init rclpy without its signal handlers, spin the nodes on the executor they ask for
    (:func:`make_executor`) until SIGINT/SIGTERM (or ``until()``), then shut down cleanly
    (exit within ~0.1 s)."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    nodes = list(make_nodes())
    quiet_gc()
    executor = make_executor(nodes)
    for n in nodes:
        executor.add_node(n)
    try:
        while not stop and rclpy.ok() and not (until and until()):
            executor.spin_once(timeout_sec=0.1)
    finally:
        teardown(executor, nodes)
    return 0


def teardown(executor, nodes: Sequence[Node], context=None) -> None:
    """Close the nodes (``close()`` where they have one), stop the executor, shut rclpy down."""
    for n in nodes:
        close = getattr(n, "close", None)
        if close:
            close()
    executor.shutdown(timeout_sec=1.0)
    for n in nodes:
        n.destroy_node()
    if rclpy.ok(context=context):
        rclpy.shutdown(context=context)
