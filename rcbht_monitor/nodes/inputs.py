"""What a node takes in: the guard every subscription and timer callback runs through
(:class:`Inputs`), a message seen on a topic's two subscriptions told from a new one, and the
input subscriptions that no executor spins (polled)."""

from __future__ import annotations

import functools
import traceback
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile

from rcbht_monitor.nodes.qos import QOS_FIX, qos_policy_name
from rcbht_monitor.nodes.topics import TOPICS
from rcbht_monitor.online.validation import InputStats, InvalidMessageError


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


class Inputs:
    """A node's guard on what it takes: every subscription and timer callback runs through
    :meth:`guard`, so a message that fails its checks (:class:`InvalidMessageError`) is
    dropped and counted, and any other exception is logged with the topic and counted; the
    node keeps running; nothing runs once the node is deactivated (a managed node, see
    nodes/lifecycle.py). Logs are rate-limited; the counts go to ``/diagnostics`` as the
    ``rcbht: inputs`` status (WARN while rejections come, one OK after, then nothing).

    Args:
        node: the node it guards (it publishes the statuses).
        period: s between two looks at whether a status is due.
    """

    def __init__(self, node: Node, period: float = 1.0) -> None:
        self.node = node
        self.borrowed: list = []  # event handlers of subscriptions of an unspun input node
        self.incompatible: dict[tuple[str, str], int] = {}  # (topic, policy) -> count
        self.stats = InputStats()
        self.pub = node.create_publisher(DiagnosticArray, TOPICS["diagnostics"], 10)
        node.create_timer(period, self.guard("diagnostics", self.report))

    def guard(self, topic: str, callback: Callable) -> Callable:
        """``callback`` run through the guard.

        Args:
            topic: what the counts and logs name (a topic, or e.g. ``tick``).
            callback: a subscription or timer callback.

        Returns:
            A callback with the same signature (rclpy reads it) that never raises.
        """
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
        """A subscription whose callback runs through :meth:`guard` and whose
        incompatible-QoS events the node reports (:meth:`qos_incompatible`), also when
        ``owner`` is an input node no executor spins (its event handlers are then waited on
        by this node).

        Args:
            msg_type: the message type.
            topic: the topic name.
            callback: the message callback.
            qos: the subscription's QoS profile.
            owner: the node that subscribes (None: the guarded node).
            raw: take the serialised bytes.
            expected: the QoS policies whose incompatibility is not reported (e.g.
                ``DURABILITY`` on the latched one of a topic's two subscriptions).

        Returns:
            The subscription.
        """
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
        """Count messages dropped (logged rate-limited).

        Args:
            topic: the topic they came on.
            reason: why they were dropped (a short token).
            detail: what the log says (default: ``reason``).
            n: how many.
        """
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
    node (the segmenter's and the recorder's).

    Returns:
        None, the node's new ``inputs``.
    """
    if checks is not None:
        checks.release()
    if inputs is not None:
        inputs.destroy_node()


def take_message(sub) -> bool:
    """Take one message of a subscription no executor spins (polled inputs: the segmenter,
    the recorder) and run its callback with the message info.

    Returns:
        False when no message waits.
    """
    with sub.handle:
        got = sub.handle.take_message(sub.msg_type, sub.raw)
    if got is None:
        return False
    sub.callback(*got)
    return True
