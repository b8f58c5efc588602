"""failure_monitor: state summaries in; verdicts, /diagnostics and the failure alarm out."""

from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from std_msgs.msg import Bool, String

from rcbht_monitor.learn.bundle import load_bundle
from rcbht_monitor.nodes.verdicts import status
from rcbht_monitor.online.monitor import MonitorCore
from rcbht_monitor.online.validation import (
    Runs,
    prefix_message,
    run_announcement,
    summary_message,
)

from .common import PRIORITY, TOPICS, Inputs, declare, latched, reliable, run, to_json

PARAMS = {
    "model": "",   # model bundle path ("" = the bundle shipped with the package)
    "task": "",    # task file: the bundle must have been trained for it ("" = no check)
    "executor": "events",  # events (less CPU and latency) | single (single-threaded)
    **PRIORITY,
}


class FailureMonitor(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("failure_monitor", **kwargs)
        p = declare(self, PARAMS)
        # refuses a bundle that does not fit this code, or (given) the task
        bundle = load_bundle(p["model"] or None, p["task"] or None)
        self.model = f"{bundle.path} sha256:{bundle.file_sha256}"
        bundle.warm_up()
        # summaries composed before now (latched, of the trials before a restart) come
        # flagged `reissued`
        self.core = MonitorCore(bundle, announced=Runs(), started=time.time())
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
        self.handed = 0  # state summaries handed over in-process (see all_in_one)
        self.get_logger().info(f"model {self.model}")
        if bundle.anytime is None:
            self.get_logger().warning("the bundle has no anytime model: verdicts at the end of "
                                      "each state only, no rcbht/p_failure")

    def on_run(self, msg: String) -> None:
        """A run the segmenter announced: judge what waited for it; count what was dropped
        (messages of runs never announced)."""
        for kind, data, received in self.core.announce(run_announcement(msg.data)):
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
        self.handed += 1
        self.judge(summary, time.time())

    def judge(self, summary: dict, received: float) -> None:
        """Publish the verdict of a state summary that arrived at ``received`` (wall time)."""
        before = self.core.key
        self.publish(before, [self.core.summary(summary, received)])

    def on_prefix(self, msg: String) -> None:
        self.prefix(prefix_message(msg.data), time.time())

    def prefix(self, data: dict, received: float) -> None:
        """Publish the p_failure update (and alarm) of prefix features."""
        before = self.core.key
        update, alarm = self.core.prefix(data, received)
        if update is not None:
            self.pub_p.publish(to_json(update))
        self.publish(before, [alarm])

    def publish(self, before: tuple | None, verdicts: list[dict | None]) -> None:
        """Publish the verdicts; the alarm: reset when the current trial run changed (from
        ``before``), then the core's latch."""
        if self.core.key != before:
            self.set_alarm(False)
        for v in verdicts:
            if v is not None:
                self.publish_verdict(v)
        self.set_alarm(self.core.alarm)

    def publish_verdict(self, v: dict) -> None:
        st = status(v, self.model)
        self.pub_verdict.publish(st)
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)

    def set_alarm(self, on: bool) -> None:
        if on != self.alarm:
            self.alarm = on
            self.pub_alarm.publish(Bool(data=on))


def main(args: list[str] | None = None) -> int:
    return run(lambda: [FailureMonitor()], args if args is not None else sys.argv)


if __name__ == "__main__":
    sys.exit(main())
