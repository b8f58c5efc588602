"""failure_monitor: state summaries in; verdicts, /diagnostics and the failure alarm out."""

from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from std_msgs.msg import Bool, String

from rcbht_monitor.learn.bundle import ModelBundle, load_bundle
from rcbht_monitor.nodes.verdicts import status
from rcbht_monitor.online.model_swap import SwappingMonitor
from rcbht_monitor.online.validation import (
    Runs,
    prefix_message,
    run_announcement,
    summary_message,
)

from .inputs import Inputs
from .lifecycle import Steps, run_node
from .parameters import PRIORITY, Param, declare, executor_param, values, watch
from .qos import latched, reliable
from .topics import TOPICS, to_json

PARAMS = (
    Param("model", "", "model bundle path; \"\" = the bundle shipped with the package",
          runtime="loaded and checked at once (refused with the reason if it does not load or "
                  "is of another task or profile); the running trial finishes on the old "
                  "bundle, the next trial uses the new one"),
    Param("task", "", "task file the bundle must have been trained for (\"\" = no check; a "
          "summary of another task than the bundle's gets no verdict anyway)"),
    executor_param(),
    *PRIORITY,
)


def model_id(bundle: ModelBundle) -> str:
    """A bundle as verdicts and logs name it: its path and file SHA-256."""
    return f"{bundle.path} sha256:{bundle.file_sha256}"


class FailureMonitor(Steps, Node):
    """The monitor (managed: ``managed(FailureMonitor)``, nodes/lifecycle.py)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("failure_monitor", **kwargs)
        declare(self, PARAMS)
        self.core: SwappingMonitor | None = None
        self.bundle: ModelBundle | None = None  # the one the next activation starts with
        self.handed = 0  # state summaries handed over in-process (see all_in_one)
        watch(self, PARAMS, {"model": self.request_swap}, {"model": self.load_model})
        self.bring_up()

    def setup(self) -> None:
        """(configure) The bundle, checked against this code and (given) the task."""
        p = values(self, PARAMS)
        # refuses a bundle that does not fit this code, or (given) the task
        bundle = load_bundle(p["model"] or None, p["task"] or None)
        bundle.warm_up()
        self.bundle = bundle
        self.get_logger().info(f"model {model_id(bundle)}")
        if bundle.anytime is None:
            self.get_logger().warning("the bundle has no anytime model: verdicts at the end of "
                                      "each state only, no rcbht/p_failure")

    def forget(self) -> None:
        self.bundle = self.core = None

    def start(self) -> None:
        """(activate) A fresh core (summaries composed before now come flagged
        ``reissued``) judging with the configured bundle, or after a deactivate the last
        core's (its pending swap's, if any), the outputs and the inputs."""
        if self.core is not None:
            if self.core.pending is not None:
                self.get_logger().info(f"model swapped at activation: {model_id(self.core.current)}"
                                       f" -> {model_id(self.core.pending)}")
            self.bundle = self.core.pending or self.core.current
        self.model = model_id(self.bundle)
        self.core = SwappingMonitor(self.bundle, announced=Runs(), started=time.time())
        self.checks = Inputs(self)
        self.dropped = 0  # held messages of runs never announced, reported
        self.pub_verdict = self.create_publisher(DiagnosticStatus, TOPICS["verdict"], latched(10))
        self.pub_diag = self.create_publisher(DiagnosticArray, TOPICS["diagnostics"], 10)
        self.pub_alarm = self.create_publisher(Bool, TOPICS["alarm"], latched(1))
        self.pub_p = self.create_publisher(String, TOPICS["p_failure"], reliable(100))
        self.checks.subscribe(String, TOPICS["runs"], self.on_run, latched(10))
        self.checks.subscribe(String, TOPICS["summary"], self.on_summary, latched(20))
        self.checks.subscribe(String, TOPICS["prefix"], self.on_prefix, reliable())
        self.alarm: bool | None = None

    # ------------------------------------------------------------------ live model swap
    def load_model(self, path: str) -> ModelBundle:
        """(on-set ``model``) The bundle at ``path``, loaded and warmed up.

        Raises:
            ValueError: it does not load, or does not fit what runs now (the ``task``
                parameter, else the current bundle's task; its profile and anytime grid);
                the message says why.
        """
        current = (self.core.pending or self.core.current) if self.core else self.bundle
        if current is None:  # unconfigured: configure loads it (checked here already)
            return self._load(path, str(self.get_parameter("task").value) or None)
        task = str(self.get_parameter("task").value) or current.task
        bundle = self._load(path, task)
        if bundle.profile != current.profile:
            raise ValueError(f"model not changed: bundle {bundle.path} uses threshold profile "
                             f"{bundle.profile!r}, the running one {current.profile!r} (the "
                             "segmenter's and composers'; restart them with it)")
        theirs, ours = (b.anytime.eval_period if b.anytime else None for b in (bundle, current))
        if theirs is not None and ours is not None and theirs != ours:
            raise ValueError(f"model not changed: bundle {bundle.path} has an anytime grid of "
                             f"{theirs} s, the running one {ours} s (the segmenter's "
                             "eval_period; restart it with the new one)")
        bundle.warm_up()
        return bundle

    @staticmethod
    def _load(path: str, task: str | None) -> ModelBundle:
        try:
            return load_bundle(path or None, task)
        except (OSError, ValueError) as exc:  # ModelBundleError, TaskError are ValueErrors
            raise ValueError(f"model not changed: {exc}") from None

    def request_swap(self, bundle: ModelBundle) -> None:
        """(post-set ``model``) Judge the trials that start from now on with ``bundle`` (an
        inactive node: from its next activation on)."""
        if self.core is None:  # configured, never activated yet (else: configure loads it)
            if self.bundle is not None:
                self.get_logger().info(f"model {model_id(bundle)}: from the activation")
                self.bundle = bundle
            return
        old = self.core.current
        replaced = self.core.swap(bundle)
        note = f" (replaces the pending {model_id(replaced)})" if replaced is not None else ""
        when = "the next trial" if self.active else "the activation"
        text = f"model change {model_id(old)} -> {model_id(bundle)}: from {when}{note}"
        self.get_logger().info(text)
        self.report_model(old, bundle, "pending", text)

    def report_swaps(self) -> None:
        """Log and report the swaps that took effect (at a new run's announcement)."""
        done, self.core.swaps = self.core.swaps, []
        for sw in done:
            self.model = model_id(sw.new)
            text = f"model swapped at trial {sw.trial!r}: {model_id(sw.old)} -> {self.model}"
            self.get_logger().info(text)
            self.report_model(sw.old, sw.new, "applied", text, {"trial": sw.trial,
                                                               "run": sw.run})

    def report_model(self, old: ModelBundle, new: ModelBundle, state: str, text: str,
                     extra: dict[str, str] | None = None) -> None:
        """The ``rcbht: model`` status on /diagnostics: both bundles, both SHA-256 (an
        inactive managed node: on its lifecycle status publisher)."""
        values = {"state": state, "old_model": str(old.path), "old_sha256": old.file_sha256,
                  "new_model": str(new.path), "new_sha256": new.file_sha256, **(extra or {})}
        st = DiagnosticStatus(level=DiagnosticStatus.OK, name="rcbht: model", message=text,
                              hardware_id=self.get_fully_qualified_name(),
                              values=[KeyValue(key=k, value=v) for k, v in values.items()])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        (self.pub_diag if self.active else self.pub_lifecycle).publish(arr)

    def on_run(self, msg: String) -> None:
        """A run the segmenter announced: judge what waited for it; count what was dropped
        (messages of runs never announced)."""
        held = self.core.announce(run_announcement(msg.data))
        self.report_swaps()
        for kind, data, received in held:
            if kind == "summary":
                self.judge(data, received)
            else:
                self.prefix(data, received)
        if self.core.dropped > self.dropped:
            self.checks.reject("held", "unannounced-run", "state summaries or prefix features "
                               "of runs the segmenter never announced: dropped",
                               self.core.dropped - self.dropped)
            self.dropped = self.core.dropped

    def on_summary(self, msg: String) -> None:
        self.judge(summary_message(msg.data), time.time())

    def handed_over(self, summary: dict) -> None:
        """A state summary that a composer in this process hands over as it is built (see
        ``all_in_one``); the topic's copy of it comes later and is skipped as judged."""
        if not self.active:
            return  # a managed monitor, inactive
        self.handed += 1
        self.judge(summary, time.time())

    def judge(self, summary: dict, received: float) -> None:
        """Publish the verdict of a state summary that arrived at ``received`` (wall time)."""
        before = self.core.key
        self.publish(before, self.core.summary(summary, received), summary)

    def on_prefix(self, msg: String) -> None:
        self.prefix(prefix_message(msg.data), time.time())

    def prefix(self, data: dict, received: float) -> None:
        """Publish the p_failure update (and alarm) of prefix features."""
        before = self.core.key
        update, alarm = self.core.prefix(data, received)
        if update is not None:
            self.pub_p.publish(to_json(update))
        self.publish(before, alarm, data)

    def publish(self, before: tuple | None, verdict: dict | None, msg: dict) -> None:
        """Publish the verdict (if any) of ``msg`` with the bundle that judged it; the
        alarm: reset when the current trial run changed (from ``before``), then the core's
        latch."""
        if self.core.key != before:
            self.set_alarm(False)
        if verdict is not None:
            self.publish_verdict(verdict, model_id(self.core.bundle_of(msg)))
        self.set_alarm(self.core.alarm)

    def publish_verdict(self, v: dict, model: str) -> None:
        st = status(v, model)
        self.pub_verdict.publish(st)
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)

    def set_alarm(self, on: bool) -> None:
        if on != self.alarm:
            self.alarm = on
            self.pub_alarm.publish(Bool(data=on))


def main(args: list[str] | None = None) -> int:
    """``failure_monitor [--managed]`` (``--managed``: a lifecycle node)."""
    return run_node(FailureMonitor, args)


if __name__ == "__main__":
    sys.exit(main())
