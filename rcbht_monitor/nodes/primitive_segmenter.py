"""primitive_segmenter: wrench + controller state in, closed primitives and checkpoints out."""

from __future__ import annotations

import sys
import time

from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import String

from ..online import SegmenterCore
from ..taxonomy import load_config
from .common import TOPICS, declare, latched, reliable, run, stamp_ns, to_json, wrench_qos

PARAMS = {
    "profile": "online",          # taxonomy threshold profile (online | reference)
    "wrench_qos": "sensor_data",  # sensor_data (best effort) | reliable
    "wrench_depth": 5000,         # subscription queue depth of the wrench topic
    "reorder_samples": 20,        # samples held back to place a late state message exactly
    "wrench_timeout": 1.0,        # s without a sample that end the trial
    "end_hold": 1.0,              # s of quiet after `end` before the trial's last verdicts
    "eval_period": 0.1,           # s of message time between anytime evaluations (0: none)
    "startup_hold": 4.0,          # s after start that samples wait for the latched state history
    "executor": "single",         # single only: it orders by message info (source timestamps),
                                  # which Jazzy's events executor does not pass to callbacks
}


class PrimitiveSegmenter(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("primitive_segmenter", **kwargs)
        p = declare(self, PARAMS)
        if p["executor"] != "single":
            raise ValueError("primitive_segmenter: executor must be 'single' (the events "
                             "executor passes no message info, and the segmenter orders wrench "
                             f"and state messages by their source timestamps), got "
                             f"{p['executor']!r}")
        self.timeout = float(p["wrench_timeout"])
        self.core = SegmenterCore(load_config(p["profile"]), int(p["reorder_samples"]),
                                  float(p["end_hold"]), float(p["eval_period"]),
                                  float(p["startup_hold"]))
        self.out = self.create_publisher(String, TOPICS["primitives"], reliable())
        self.create_subscription(WrenchStamped, TOPICS["wrench"], self.on_wrench,
                                 wrench_qos(p["wrench_qos"], int(p["wrench_depth"])))
        self.create_subscription(String, TOPICS["state"], self.on_state, latched(10))
        self.create_subscription(String, TOPICS["trial"], self.on_trial, latched(1))
        # a steady clock: the trial-end hold and the wrench timeout must run even when
        # use_sim_time is set and /clock has stopped
        self.create_timer(0.02, self.on_tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.started_ns = time.time_ns()

    def send(self, msgs: list[dict]) -> None:
        for m in msgs:
            self.out.publish(to_json(m))

    def on_wrench(self, msg: WrenchStamped, info) -> None:
        f, m = msg.wrench.force, msg.wrench.torque
        self.send(self.core.wrench(stamp_ns(msg.header.stamp), [f.x, f.y, f.z, m.x, m.y, m.z],
                                   int(info.get("source_timestamp", 0)),
                                   info.get("publication_sequence_number")))

    def on_state(self, msg: String, info) -> None:
        source = int(info.get("source_timestamp", 0))
        if source and source < self.started_ns:  # history of a latched topic: what runs now
            self.send(self.core.history("state", msg.data))
            return
        self.send(self.core.state(msg.data, source))

    def on_trial(self, msg: String, info) -> None:
        source = int(info.get("source_timestamp", 0))
        if source and source < self.started_ns:  # history: the trial that is running now
            self.send(self.core.history("trial", msg.data))
            return
        self.send(self.core.set_trial_name(msg.data, source))

    def on_tick(self) -> None:
        self.send(self.core.tick(self.timeout))

    def close(self) -> None:
        self.send(self.core.end("shutdown"))


def main(args: list[str] | None = None) -> int:
    return run(lambda: [PrimitiveSegmenter()], args if args is not None else sys.argv)


if __name__ == "__main__":
    sys.exit(main())
