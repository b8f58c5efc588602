"""trial_recorder: the task's wrench and state topics in, one rosbag2 MCAP bag per trial and
LABELS.csv out; live labels from ``rcbht/label`` (the rules: :mod:`rcbht_monitor.io.recording`)."""

from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from rcbht_monitor.io.recording import STATE, WRENCH, LabelRejectedError, Recorded, TrialRecorder
from rcbht_monitor.nodes.inputs import Deduplicate, Inputs, close_input_node, take_message
from rcbht_monitor.nodes.lifecycle import Steps, run_node
from rcbht_monitor.nodes.parameters import Param, declare, values, watch, wrench_params
from rcbht_monitor.nodes.qos import latched, reliable, wrench_qos
from rcbht_monitor.nodes.task_params import input_topic, node_task
from rcbht_monitor.nodes.topics import TOPICS
from rcbht_monitor.online.validation import MAX_TEXT, state_name

LABEL_TOPIC = TOPICS["label"]
PARAMS = (
    Param("output", "", "folder of the bags (one per trial) and LABELS.csv; created; required"),
    Param("task", "", "task file: topics, states, end_states, idle_timeout (\"\" = the "
          "shipped hiro_snap)"),
    *wrench_params("between two polls"),
    Param("reorder_window", 0.2, "s each message is held so both topics are recorded in "
          "publication order", low=0.0),
    Param("prefix", "trial-", "bag names: <prefix><YYYYmmdd-HHMMSS-mmm>, the trial's start "
          "(local time)"),
    Param("labels", True, "take live labels from rcbht/label (success | failure[:class], "
          "[@trial]: a named trial)"),
    Param("tick_period", 0.01, "s between polls of the inputs (each records what the window "
          "released)", runtime="applied at once", low=0.0001),
)
CLOCK_SKEW_NS = 5_000_000_000  # a source timestamp further from this clock: arrival time used


class TrialRecorderNode(Steps, Node):
    """The recorder (managed: ``managed(TrialRecorderNode)``, nodes/lifecycle.py)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("trial_recorder", **kwargs)
        declare(self, PARAMS)
        self.core = None  # built at activate
        self.checks: Inputs | None = None
        self.inputs: Node | None = None
        self.tick_timer = None
        watch(self, PARAMS, {"tick_period": self.set_tick_period})
        self.bring_up()

    def setup(self) -> None:
        """(configure) The output folder (required) and the task."""
        if not str(self.get_parameter("output").value):
            raise ValueError("trial_recorder: parameter 'output' is empty (the folder to "
                             "record the trials into)")
        self.task = node_task(self)

    def forget(self) -> None:
        self.task = None

    def start(self) -> None:
        """(activate) The inputs (polled from an input node), the recorder core (the
        running trial of the topics from now on), the tick."""
        p = values(self, PARAMS)
        task = self.task
        self.checks = Inputs(self)
        guard = self.checks.guard
        self.pub_diag = self.create_publisher(DiagnosticArray, TOPICS["diagnostics"], 10)
        state, wrench = input_topic(task, "state"), input_topic(task, "wrench")
        self.topics = {"wrench": wrench, "state": state}
        self.seen_state = Deduplicate()
        self.started_ns = time.time_ns()
        self.history = 0
        # polled every tick (no executor wakes per sample): a node of their own, not spun
        self.inputs = Node(f"{self.get_name()}_input", namespace=self.get_namespace(),
                           context=self.context, start_parameter_services=False)
        # the state topic twice, as the segmenter: latched and volatile publishers both match
        sub = self.checks.subscribe
        subs = self.polled = [
            sub(String, state, self.on_state, latched(10), self.inputs, raw=True,
                expected=("DURABILITY",)),
            sub(String, state, self.on_state, reliable(100), self.inputs, raw=True),
            sub(WrenchStamped, wrench, self.on_wrench,
                wrench_qos(p["wrench_qos"], int(p["wrench_depth"])), self.inputs, raw=True)]
        if p["labels"]:
            sub(String, LABEL_TOPIC, self.on_label, reliable(10))
        # the resolved names (namespace, remapping), as ros2 bag record names the topics
        self.core = TrialRecorder(str(p["output"]), task, subs[2].topic_name,
                                  subs[0].topic_name, float(p["reorder_window"]),
                                  str(p["prefix"]))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.tick_timer = self.create_timer(float(p["tick_period"]), guard("tick", self.on_tick),
                                            clock=steady)
        self.get_logger().info(f"recording task {task.name!r} ({wrench}, {state}) into "
                               f"{self.core.out}")

    def set_tick_period(self, value: float) -> None:
        if self.tick_timer is None or not self.active:
            return  # (read again at activate)
        self.tick_timer.timer_period_ns = round(float(value) * 1e9)
        self.tick_timer.reset()

    def _log_time(self, info) -> int:
        """The publication time (DDS source timestamp), else the arrival time."""
        now, source = time.time_ns(), int(info.get("source_timestamp", 0))
        return source if source and abs(source - now) < CLOCK_SKEW_NS else now

    def on_wrench(self, data: bytes, info) -> None:
        self.core.take(WRENCH, self._log_time(info), data)

    def on_state(self, data: bytes, info) -> None:
        if not self.seen_state.first(data, info):
            return  # the same message, from the other subscription
        source = int(info.get("source_timestamp", 0))
        if source and source < self.started_ns:  # a latched topic's history: not recorded
            self.history += 1
            return
        text = state_name(deserialize_message(data, String).data)  # a longer one rejected
        self.core.take(STATE, self._log_time(info), data, text)

    def poll(self) -> None:
        """Take every message waiting on the inputs."""
        for sub in self.polled:
            while take_message(sub):
                pass

    def on_tick(self) -> None:
        self.poll()
        self.core.tick()
        self.report_finished()

    def report_finished(self) -> None:
        """One ``rcbht: recorder`` status (and a log line) per trial written."""
        done, self.core.finished = self.core.finished, []
        for rec in done:
            warn = not rec.complete or "outside the task" in rec.note
            text = (f"trial {rec.row}: {rec.samples} samples, states {', '.join(rec.states)}"
                    + (f" ({rec.note})" if rec.note else "") + f"; in {self.core.csv}")
            (self.get_logger().warning if warn else self.get_logger().info)(text)
            self.publish_status("rcbht: recorder", DiagnosticStatus.WARN if warn else
                                DiagnosticStatus.OK, text, self._values(rec))

    def _values(self, rec: Recorded) -> dict[str, str]:
        return {"bag": str(rec.bag), "samples": str(rec.samples), "complete": str(rec.complete),
                "note": rec.note, **{k: str(v) for k, v in self.core.counts.items()}}

    def on_label(self, msg: String) -> None:
        text = msg.data[:MAX_TEXT]
        running = self.core.running
        try:
            rec = self.core.label(text)
        except LabelRejectedError as e:
            self.checks.stats.count(LABEL_TOPIC, f"label-{e.reason}")  # on rcbht: inputs
            self.get_logger().error(f"{LABEL_TOPIC}: label rejected: {e}")
            self.publish_status("rcbht: labels", DiagnosticStatus.WARN, f"rejected: {e}",
                                {"label": text[:80], "reason": e.reason})
            return
        text = f"{rec.row} labelled {rec.label}" + (" (the next trial is running)"
                                                     if running else "")
        self.get_logger().info(f"{LABEL_TOPIC}: {text}")
        self.publish_status("rcbht: labels", DiagnosticStatus.OK, text,
                            {"trial": rec.row, "label": rec.label or ""})

    def publish_status(self, name: str, level: int, message: str,
                       values: dict[str, str]) -> None:
        st = DiagnosticStatus(level=level, name=name, message=message,
                              hardware_id=self.get_fully_qualified_name(),
                              values=[KeyValue(key=k, value=v) for k, v in values.items()])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)

    def finish(self, why: str) -> None:
        """Record what is waiting and held; close the running trial's bag (incomplete)."""
        self.poll()
        self.core.stop()
        self.report_finished()

    def close_inputs(self) -> None:
        """Hand the borrowed event handlers back, then destroy the input node."""
        self.inputs = close_input_node(self.checks, self.inputs)
        self.tick_timer = None


def main(args: list[str] | None = None) -> int:
    """``trial_recorder [--managed]`` (``--managed``: a lifecycle node)."""
    return run_node(TrialRecorderNode, args)


if __name__ == "__main__":
    sys.exit(main())
