"""Shared pieces of the rclpy nodes: QoS profiles, JSON strings, guarded input callbacks,
clean SIGINT/SIGTERM exit."""

from __future__ import annotations

import functools
import gc
import json
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.event_handler import SubscriptionEventCallbacks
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

from rcbht_monitor.nodes.parameters import PRIORITY
from rcbht_monitor.online.validation import InputStats, InvalidMessageError

TOPICS = {
    "wrench": "wrench",
    "state": "controller_state",
    "trial": "rcbht/trial",
    "primitives": "rcbht/primitives",
    "runs": "rcbht/runs",
    "composites": "rcbht/composites",
    "behaviors": "rcbht/behaviors",
    "summary": "rcbht/state_summary",
    "prefix": "rcbht/prefix",
    "p_failure": "rcbht/p_failure",
    "verdict": "rcbht/verdict",
    "alarm": "rcbht/failure_alarm",
    "diagnostics": "/diagnostics",
}


class Deduplicate:
    """Tells a message seen on two subscriptions of one topic (a latched and a volatile one,
    so that publishers of either durability match) from a new one: by its DDS source
    timestamp, publication sequence number and data."""

    def __init__(self, keep: int = 256) -> None:
        self.keys: dict[tuple, None] = {}
        self.keep = keep

    def first(self, data: str, info) -> bool:
        """True the first time this message is seen."""
        key = (int(info.get("source_timestamp", 0)), info.get("publication_sequence_number"),
               data)
        if key[0] and key in self.keys:
            return False
        self.keys[key] = None
        if len(self.keys) > self.keep:
            del self.keys[next(iter(self.keys))]
        return True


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


class Inputs:
    """A node's guard on what it takes: every subscription and timer callback runs through
    :meth:`guard`, so a message that fails its checks (:class:`InvalidMessageError`) is
    dropped and counted, and any other exception is logged with the topic and counted; the
    node keeps running; nothing runs once the node is deactivated (a managed node, see
    nodes/lifecycle.py). Logs are rate-limited; the counts go to ``/diagnostics`` as the
    ``rcbht: inputs`` status (WARN while rejections come, one OK after, then nothing)."""

    def __init__(self, node: Node, period: float = 1.0) -> None:
        self.node = node
        self.borrowed: list = []  # event handlers of subscriptions of an unspun input node
        self.incompatible: dict[tuple[str, str], int] = {}  # (topic, policy) -> count
        self.stats = InputStats()
        self.pub = node.create_publisher(DiagnosticArray, TOPICS["diagnostics"], 10)
        node.create_timer(period, self.guard("diagnostics", self.report))

    def guard(self, topic: str, callback: Callable) -> Callable:
        """``callback`` with the same signature (rclpy reads it), never raising."""
        @functools.wraps(callback)
        def call(*args: Any) -> None:
            if not getattr(self.node, "active", True):
                return  # a managed node deactivated (an event queued before it ran)
            try:
                callback(*args)
            except InvalidMessageError as e:
                self.reject(topic, e.reason, str(e))
            except Exception as e:  # noqa: BLE001 -- the last resort: the node lives on
                if self.stats.count(topic, f"exception:{type(e).__name__}"):
                    self.node.get_logger().error(
                        f"{topic}: callback raised {type(e).__name__}: {str(e)[:200]} "
                        f"(dropped; the node goes on)\n{traceback.format_exc(limit=4)[-2000:]}")
        return call

    def subscribe(self, msg_type: Any, topic: str, callback: Callable, qos: QoSProfile,
                  owner: Node | None = None, raw: bool = False,
                  expected: tuple[str, ...] = ()):
        """A subscription of ``owner`` (default: the node) whose callback runs through
        :meth:`guard` and whose incompatible-QoS events the node reports
        (:meth:`qos_incompatible`; but for the ``expected`` policies, e.g. ``DURABILITY`` on
        the latched one of a topic's two subscriptions), also when ``owner`` is an input
        node no executor spins (its event handlers are then waited on by this node)."""
        owner = owner or self.node

        def incompatible(info: Any) -> None:
            if qos_policy_name(info.last_policy_kind) not in expected:
                self.qos_incompatible(topic, info)

        events = SubscriptionEventCallbacks(incompatible_qos=self.guard(topic, incompatible))
        sub = owner.create_subscription(msg_type, topic, self.guard(topic, callback), qos,
                                        event_callbacks=events, raw=raw)
        if owner is not self.node:
            for handler in sub.event_handlers:
                self.node.add_waitable(handler)
                self.borrowed.append(handler)
        return sub

    def release(self) -> None:
        """Hand the borrowed event handlers back (before the input node is destroyed)."""
        for handler in self.borrowed:
            self.node.remove_waitable(handler)
        self.borrowed = []

    def qos_incompatible(self, topic: str, info: Any) -> None:
        """A publisher on ``topic`` whose QoS does not match the subscription (its messages
        never arrive): an error on the log and an ERROR status ``rcbht: qos`` on
        /diagnostics naming the topic and the policy."""
        policy = qos_policy_name(info.last_policy_kind)
        key = (topic, policy)
        if int(info.total_count) <= self.incompatible.get(key, 0):
            return  # reported (by the topic's other subscription)
        self.incompatible[key] = int(info.total_count)
        text = (f"{topic}: a publisher offers QoS incompatible with this node's subscription "
                f"({policy}; {info.total_count} so far): none of its messages is received"
                f"{QOS_FIX.get(policy, '')}")
        self.node.get_logger().error(text)
        st = DiagnosticStatus(level=DiagnosticStatus.ERROR, name="rcbht: qos", message=text,
                              hardware_id=self.node.get_fully_qualified_name(),
                              values=[KeyValue(key="topic", value=topic),
                                      KeyValue(key="policy", value=policy),
                                      KeyValue(key="count", value=str(info.total_count))])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(arr)

    def reject(self, topic: str, reason: str, detail: str = "", n: int = 1) -> None:
        """Count ``n`` messages of ``topic`` dropped for ``reason`` (logged rate-limited)."""
        for _ in range(n - 1):
            self.stats.count(topic, reason)
        if self.stats.count(topic, reason):
            total = self.stats.counts[(topic, reason)]
            self.node.get_logger().warning(
                f"{topic}: message rejected ({detail[:200] or reason}); {total} so far")

    def note(self, key: str, message: str) -> None:
        """A condition reported once (logged, and on the inputs status from now on)."""
        if self.stats.note(key, message):
            self.node.get_logger().warning(message)

    def report(self) -> None:
        """Publish the ``rcbht: inputs`` status when one is due."""
        due = self.stats.status()
        if due is None:
            return
        warn, values = due
        total = self.stats.total
        st = DiagnosticStatus(
            level=DiagnosticStatus.WARN if warn else DiagnosticStatus.OK, name="rcbht: inputs",
            message=(f"{total} input message(s) rejected" if warn else
                     f"no rejection for {self.stats.quiet:g} s ({total} before)"),
            hardware_id=self.node.get_fully_qualified_name(),
            values=[KeyValue(key=k, value=v) for k, v in values.items()])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(arr)


def close_input_node(checks: Inputs | None, inputs: Node | None) -> None:
    """Hand the event handlers ``checks`` borrowed back, then destroy the unspun input
    node (the segmenter's and the recorder's); returns None, the node's new ``inputs``."""
    if checks is not None:
        checks.release()
    if inputs is not None:
        inputs.destroy_node()


QOS_FIX = {
    "RELIABILITY": " (publish it reliable; for the wrench, or subscribe with wrench_qos: "
                   "sensor_data)",
    "DURABILITY": " (a transient-local subscription needs a transient-local publisher)",
}


def qos_policy_name(kind: Any) -> str:
    """``RELIABILITY`` for the policy kind of a QoS event."""
    name = getattr(kind, "name", str(kind))
    return name.removeprefix("RMW_QOS_POLICY_")


def take_message(sub) -> bool:
    """Take one message of a subscription no executor spins and run its callback with the
    message info; False when none waits (polled inputs: the segmenter, the recorder)."""
    with sub.handle:
        got = sub.handle.take_message(sub.msg_type, sub.raw)
    if got is None:
        return False
    sub.callback(*got)
    return True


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
    events executor; docs/performance.md compares the two) only when every node asks for it,
    else ``single``; ``single`` where rclpy has no events executor (older Jazzy)."""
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


def set_priority(nodes: Sequence[Node]) -> None:
    """Apply the nodes' ``nice`` and ``realtime_priority`` to every thread of their process
    (DDS's included; threads started later inherit them); nodes sharing a process give it
    the lowest nice and the highest realtime priority among them. A priority the process
    may not take (no CAP_SYS_NICE, no rtprio limit) is a warning; scheduling stays normal."""
    asked = [{k.name: int(n.get_parameter(k.name).value) for k in PRIORITY
              if n.has_parameter(k.name)}
             for n in nodes]
    bad = [a["realtime_priority"] for a in asked if not 0 <= a.get("realtime_priority", 0) <= 99]
    if bad:
        raise ValueError(f"parameter 'realtime_priority' must be 0-99, got {bad[0]}")
    nice = min((a["nice"] for a in asked if "nice" in a), default=0)
    rt = max((a.get("realtime_priority", 0) for a in asked), default=0)
    if not (nice or rt):
        return
    tasks = "/proc/self/task"
    tids = [int(t) for t in os.listdir(tasks)] if os.path.isdir(tasks) else [0]
    try:
        for tid in tids:
            try:
                if nice:
                    os.setpriority(os.PRIO_PROCESS, tid,
                                   os.getpriority(os.PRIO_PROCESS, tid) + nice)
                if rt:
                    os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(rt))
            except ProcessLookupError:
                continue  # the thread ended meanwhile
    except (OSError, AttributeError) as e:  # PermissionError; no such call on this system
        nodes[0].get_logger().warning(
            f"nice {nice} / realtime_priority {rt} not applied ({e}): a negative nice or "
            "SCHED_FIFO needs CAP_SYS_NICE or limits (limits.conf: '@realtime - rtprio 99', "
            "'@realtime - nice -10')")


def run(make_nodes: Callable[[], Sequence[Node]], args: list[str] | None = None,
        until: Callable[[], bool] | None = None) -> int:
    """Init rclpy without its signal handlers, set the process priority the nodes ask for
    (:func:`set_priority`), spin them on the executor they ask for (:func:`make_executor`)
    until SIGINT/SIGTERM (or ``until()``, or every node a managed one shut down: finalized),
    then shut down cleanly (exit within ~0.1 s).
    A node that cannot start (a missing file, a bad parameter, task or bundle) exits with 1
    after one error line naming the cause, no traceback."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    try:
        nodes = list(make_nodes())
        set_priority(nodes)
    except (OSError, ValueError) as exc:  # a bad parameter, file, task or bundle: say which
        name = os.path.basename(args[0]) if args else "rcbht node"
        print(f"[ERROR] [{name}]: {exc}", file=sys.stderr, flush=True)
        rclpy.shutdown()
        return 1
    quiet_gc()
    executor = make_executor(nodes)
    for n in nodes:
        executor.add_node(n)
    try:
        while not stop and rclpy.ok() and not (until and until()) and not finalized(nodes):
            executor.spin_once(timeout_sec=0.1)
    finally:
        teardown(executor, nodes)
    return 0


FINAL_GRACE = 0.5  # s a process of finalized nodes still spins (the last replies go out)


def finalized(nodes: Sequence[Node]) -> bool:
    """Every node is a managed one shut down (``finalized`` the monotonic time it was) for
    :data:`FINAL_GRACE` s."""
    times = [getattr(n, "finalized", None) for n in nodes]
    return all(times) and time.monotonic() - max(times) > FINAL_GRACE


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
