"""What an operator does to a running cell without the ``ros2`` CLI (``rcbht label``,
``rcbht set-model``, ``rcbht watch``): a live label to the trial recorder, the monitor's
``model`` parameter set through its parameter services, and the cell's verdicts, trials
recorded, labels and model swaps printed as they come. Each runs a short-lived node on the
ROS domain of ``ROS_DOMAIN_ID`` (default 0)."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.context import Context
from rclpy.exceptions import InvalidNamespaceException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Bool, String

from rcbht_monitor.nodes.qos import latched, reliable
from rcbht_monitor.nodes.topics import TOPICS
from rcbht_monitor.nodes.verdicts import parse_status, why

LEVELS = {DiagnosticStatus.OK: "OK", DiagnosticStatus.WARN: "WARN",
          DiagnosticStatus.ERROR: "ERROR", DiagnosticStatus.STALE: "STALE"}
CELL_STATUSES = ("rcbht: recorder", "rcbht: labels", "rcbht: model")


@dataclass(frozen=True)
class Answer:
    """A node's answer: ``who`` (its fully qualified name), ``ok`` and its ``message``."""

    who: str
    ok: bool
    message: str


class _Session:
    """A node on a context of its own, spun in steps."""

    def __init__(self, ctx: Context, node: Node) -> None:
        self.node = node
        self.domain = ctx.get_domain_id()
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(node)

    def spin_until(self, done: Callable[[], bool], deadline: float) -> bool:
        """Spin until ``done()`` or the monotonic ``deadline``; returns ``done()``."""
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        return done()


@contextmanager
def _session(name: str, namespace: str = "") -> Iterator[_Session]:
    """A node named ``name_<pid>`` in ``namespace`` (its parameter services off; the cell's
    relative topic and node names resolve in that namespace), torn down after use."""
    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node(f"{name}_{os.getpid()}", context=ctx, namespace=namespace,
                                 start_parameter_services=False)
    except InvalidNamespaceException:
        rclpy.try_shutdown(context=ctx)
        raise ValueError(f"--namespace {namespace!r} is not a ROS namespace (names of letters, "
                         "digits and '_', not starting with a digit, joined by '/': e.g. "
                         "cell1 or /plant/cell1)") from None
    s = _Session(ctx, node)
    try:
        yield s
    finally:
        s.executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _recorders(node: Node, label_topic: str, diag_topic: str) -> set[str]:
    """The nodes subscribing to ``label_topic`` that publish on ``diag_topic`` (the
    recorders, who answer there); none while a subscriber's name is not known yet."""
    subs = _names(node.get_subscriptions_info_by_topic(label_topic))
    if None in subs:
        return set()
    return {n for n in subs & _names(node.get_publishers_info_by_topic(diag_topic)) if n}


def _names(endpoints) -> set[str | None]:
    """The fully qualified node names of graph endpoints (None: a node whose name is not
    known yet, as Fast DDS reports an endpoint before its node's name)."""
    return {None if e.node_name.startswith("_NODE_NAME_UNKNOWN") else
            f"{e.node_namespace.rstrip('/')}/{e.node_name}" for e in endpoints}


def send_label(text: str, timeout: float, namespace: str = "") -> list[Answer]:
    """Publish ``text`` once on ``rcbht/label`` (as the trial recorder subscribes it; in
    ``namespace``), once every recorder subscribing to it is matched and heard on
    /diagnostics; returns each recorder's acknowledgement (its ``rcbht: labels`` status:
    taken, or rejected and why).

    Raises:
        TimeoutError: no recorder within ``timeout`` s (nothing published), or one did not
            acknowledge within it (published: check its LABELS.csv).
    """
    with _session("rcbht_label", namespace) as s:
        acks: dict[str, Answer] = {}
        sent: list[bool] = []

        def on_diag(arr: DiagnosticArray) -> None:
            for st in arr.status:
                if sent and st.name == "rcbht: labels":
                    acks.setdefault(st.hardware_id, Answer(st.hardware_id,
                                                           st.level == DiagnosticStatus.OK,
                                                           st.message))

        pub = s.node.create_publisher(String, TOPICS["label"], reliable(10))
        diag = s.node.create_subscription(DiagnosticArray, TOPICS["diagnostics"], on_diag,
                                          reliable(100))
        deadline = time.monotonic() + timeout
        recorders: set[str] = set()

        def matched() -> bool:
            recorders.clear()
            recorders.update(_recorders(s.node, pub.topic_name, diag.topic_name))
            return bool(recorders) and pub.get_subscription_count() >= len(recorders)

        if not s.spin_until(matched, deadline):
            raise TimeoutError(f"no trial recorder subscribes to {pub.topic_name} on ROS "
                               f"domain {s.domain} within {timeout:g} s (is rcbht record, "
                               "or trial_recorder with labels true, running on this domain?); "
                               "nothing sent")
        pub.publish(String(data=text))
        sent.append(True)
        if not s.spin_until(lambda: recorders <= set(acks), deadline):
            missing = ", ".join(sorted(recorders - set(acks)))
            raise TimeoutError(f"label {text!r} sent, but {missing} did not acknowledge it "
                               f"within {timeout:g} s: check its LABELS.csv before sending "
                               "it again")
        return [acks[r] for r in sorted(recorders)]


def set_model(path: str, node_name: str, timeout: float, namespace: str = "") -> Answer:
    """Set the ``model`` parameter of ``node_name`` (a failure monitor; a relative name is
    in ``namespace``) through its SetParameters service; returns whether it was taken, and
    the node's reason if not.

    Raises:
        TimeoutError: no node of that name answered within ``timeout`` s.
    """
    with _session("rcbht_set_model", namespace) as s:
        deadline = time.monotonic() + timeout
        client = AsyncParameterClient(s.node, node_name)
        who = node_name
        if not node_name.startswith("/") and s.node.get_namespace() != "/":
            who = f"{s.node.get_namespace()}/{node_name}"
        if not client.wait_for_services(timeout_sec=timeout):
            raise TimeoutError(f"no node {who!r} answers its parameter services on ROS domain "
                               f"{s.domain} within {timeout:g} s (is the monitor running on "
                               "this domain? --node and --namespace name it)")
        future = client.set_parameters([Parameter("model", value=path)])
        if not s.spin_until(future.done, deadline):
            raise TimeoutError(f"{who} did not answer within {timeout:g} s")
        result = future.result().results[0]
        return Answer(who, bool(result.successful), result.reason)


def watch(out: Callable[[str], None], stop: Callable[[], bool] | None = None,
          namespace: str = "") -> None:
    """Print the cell as it runs: every verdict (``rcbht/verdict``, in ``namespace``), the
    failure alarm, and the ``/diagnostics`` statuses of the recorder (a trial written, a
    label taken or rejected) and of the monitor's model swaps, plus any other status when it
    changes (from OK at first); until ``stop()`` (or Ctrl-C)."""
    with _session("rcbht_watch", namespace) as s:
        def on_verdict(st: DiagnosticStatus) -> None:
            model = next((kv.value for kv in st.values if kv.key == "model"), "")
            out(verdict_line(parse_status(st), LEVELS.get(st.level, "?"), model))

        last: dict[tuple[str, str], tuple[int, str]] = {}  # other statuses: shown on change

        def on_diag(arr: DiagnosticArray) -> None:
            for st in arr.status:
                if st.name not in CELL_STATUSES:
                    key, now = (st.hardware_id, st.name), (st.level, st.message)
                    if _is_verdict(st) or last.get(key, (DiagnosticStatus.OK, "")) == now:
                        continue
                    last[key] = now
                out(f"{LEVELS.get(st.level, '?'):<5}  {st.name}: {st.message}")

        s.node.create_subscription(DiagnosticStatus, TOPICS["verdict"], on_verdict, latched(10))
        s.node.create_subscription(DiagnosticArray, TOPICS["diagnostics"], on_diag,
                                   reliable(100))
        s.node.create_subscription(Bool, TOPICS["alarm"],
                                   lambda m: out(f"alarm  rcbht/failure_alarm = {m.data}"),
                                   latched(1))
        where = s.node.get_namespace()
        out(f"watching ROS domain {s.domain}" + (f", namespace {where}" if where != "/" else "")
            + " (Ctrl-C stops)")
        s.spin_until(stop or (lambda: False), math.inf)


def verdict_line(v: dict, level: str, model: str) -> str:
    """One verdict as ``watch`` prints it: level, trial, checkpoint, outcome, p_failure,
    decision, why, and the bundle that judged it (file name and SHA-256 prefix of
    ``model``, the verdict's ``PATH sha256:HEX``)."""
    path, _, sha = model.partition(" sha256:")
    return (f"{level:<5}  {v['trial']:<24} {v['checkpoint']:<9} {v['outcome'].upper():<9} "
            f"p_failure={v['p_failure']:.3f}  {v.get('decision') or '-':<12}  "
            f"model {os.path.basename(path)} {sha[:12]}{why(v)}")


def _is_verdict(st: DiagnosticStatus) -> bool:
    return any(kv.key == "outcome" for kv in st.values)
