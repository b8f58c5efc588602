"""wrench_player: replay recorded trials (folders or rosbag2 bags) as wrench + controller state."""

from __future__ import annotations

import functools
import os
import sys
import threading
import time

from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from rcbht_monitor.io.loading import load_playbacks
from rcbht_monitor.nodes.parameters import Param, declare, executor_param, watch
from rcbht_monitor.nodes.qos import latched, reliable
from rcbht_monitor.nodes.spinning import run
from rcbht_monitor.nodes.task_params import input_topic, node_task
from rcbht_monitor.nodes.topics import TOPICS

NEXT = "from the next trial"
PARAMS = (
    Param("trial", "", "trial folder(s) or rosbag2 bag(s) to replay; several separated by ':'"),
    Param("task", "", "task file: topic names, state names, end state (\"\" = the shipped "
          "hiro_snap)"),
    Param("rate", 1.0, "real-time factor (1.0 = as recorded; 5.0 = 1 kHz for the 200 Hz data)",
          runtime=NEXT, low=0.001),
    Param("loop", False, "start again after the last trial, for ever", runtime="applied at "
          "the end of the list"),
    Param("repeat", 1, "play the list of trials this many times (without loop)",
          runtime="applied at the end of the list", low=1),
    Param("start_delay", 1.0, "s to wait before the first sample, after the subscribers "
          "matched", low=0.0),
    Param("trial_gap", 0.5, "s between two trials", runtime=NEXT, low=0.0),
    Param("publish_clock", False, "publish /clock with the recorded time (for use_sim_time "
          "nodes)"),
    Param("frame_id", "ft_sensor", "header.frame_id of the published wrench messages",
          runtime=NEXT),
    Param("exit_when_done", True, "stop the process after the last trial (ignored with loop)",
          runtime="applied at once"),
    Param("wait_for_subscribers", 5.0, "s to wait for a subscriber on wrench, "
          "controller_state, rcbht/trial", low=0.0),
    executor_param("events (rclpy's C++ events executor) | single (single-threaded); it "
                   "publishes from a thread of its own"),
)


class WrenchPlayer(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("wrench_player", **kwargs)
        p = declare(self, PARAMS)
        self.p = p
        paths = [x for x in str(p["trial"]).split(os.pathsep) if x]
        if not paths:
            raise ValueError("wrench_player: parameter 'trial' is empty (a trial folder or bag)")
        task = node_task(self)
        self.replays = [r for x in paths for r in load_playbacks(x, task)]
        for r in self.replays:
            for w in r.warnings:
                self.get_logger().warning(str(w))
        self.end_state = task.end_states[0]
        self.pub_w = self.create_publisher(WrenchStamped, input_topic(task, "wrench"),
                                           reliable(1000))
        self.pub_s = self.create_publisher(String, input_topic(task, "state"), latched(10))
        self.pub_t = self.create_publisher(String, TOPICS["trial"], latched(1))
        self.pub_c = self.create_publisher(Clock, "/clock", 10) if p["publish_clock"] else None
        self.done = threading.Event()
        self.stop = threading.Event()
        self.published = 0
        watch(self, PARAMS, {p.name: functools.partial(self.p.__setitem__, p.name)
                             for p in PARAMS if p.runtime})
        self.thread = threading.Thread(target=self._play, daemon=True)
        self.thread.start()

    def _sleep_until(self, deadline: float) -> bool:
        while not self.stop.is_set():
            left = deadline - time.monotonic()
            if left <= 0:
                return True
            time.sleep(min(left, 0.05))  # a timed sleep, not a spin: 1 kHz costs little CPU
        return False

    def _play(self) -> None:
        give_up = time.monotonic() + float(self.p["wait_for_subscribers"])
        pubs = (self.pub_w, self.pub_s, self.pub_t)
        while time.monotonic() < give_up and not self.stop.is_set():
            if all(pub.get_subscription_count() > 0 for pub in pubs):
                break
            time.sleep(0.05)
        if not self._sleep_until(time.monotonic() + float(self.p["start_delay"])):
            return
        passes = 0
        while not self.stop.is_set():
            for r in self.replays:
                if not self._play_one(r, float(self.p["rate"])):
                    return
                self._sleep_until(time.monotonic() + float(self.p["trial_gap"]))
            passes += 1
            if not self.p["loop"] and passes >= int(self.p["repeat"]):
                break
        self._sleep_until(time.monotonic() + 0.5)  # let the last messages reach subscribers
        self.done.set()

    def _play_one(self, r, rate: float) -> bool:
        self.pub_t.publish(String(data=r.trial_id))
        base = self.get_clock().now().nanoseconds
        states = dict(r.state_at)  # sample index -> [state names]
        t0, start = r.t[0], time.monotonic()
        msg = WrenchStamped()
        msg.header.frame_id = self.p["frame_id"]
        for k in range(len(r.t)):
            if not self._sleep_until(start + (r.t[k] - t0) / rate):
                return False
            ns = base + round((r.t[k] - t0) * 1e9)
            if self.pub_c is not None:
                clock = Clock()
                clock.clock.sec, clock.clock.nanosec = divmod(ns, 1_000_000_000)
                self.pub_c.publish(clock)
            for name in states.get(k, ()):
                self.pub_s.publish(String(data=name))
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            f, m = msg.wrench.force, msg.wrench.torque
            f.x, f.y, f.z, m.x, m.y, m.z = (float(v) for v in r.wrench[k])
            self.pub_w.publish(msg)
            self.published += 1
        self.pub_s.publish(String(data=self.end_state))
        return True

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=1.0)


def main(args: list[str] | None = None) -> int:
    holder: list[WrenchPlayer] = []

    def make():
        holder.append(WrenchPlayer())
        return holder

    def finished() -> bool:
        return bool(holder) and holder[0].p["exit_when_done"] and holder[0].done.is_set()

    return run(make, args if args is not None else sys.argv, until=finished)


if __name__ == "__main__":
    sys.exit(main())
