"""``rcbht replay``: replay trials through the real node graph (one process, private ROS
domain) and yield every verdict as it arrives over DDS."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator

from rcbht_monitor.io.loading import load_playbacks
from rcbht_monitor.nodes.verdicts import parse_status


def private_domain() -> int:
    """A ROS domain id for this process (100..199), unless ROS_DOMAIN_ID is set."""
    if os.environ.get("ROS_DOMAIN_ID"):
        return int(os.environ["ROS_DOMAIN_ID"])
    return 100 + os.getpid() % 100


def replay(paths: list[str], model: str | None = None, rate: float = 3.0,
           domain: int | None = None, timeout: float | None = None,
           task: str | None = None) -> Iterator[dict]:
    """Run player + segmenter + composer + monitor (every node given ``task``, a task file;
    None: the shipped default); yield verdicts (and anytime alarms, ``"checkpoint":
    "alarm"``) in arrival order.

    Raises:
        TimeoutError: not every verdict arrived in time.
    """
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from rcbht_monitor.nodes.all_in_one import build
    from rcbht_monitor.nodes.qos import latched
    from rcbht_monitor.nodes.spinning import teardown
    from rcbht_monitor.nodes.topics import TOPICS
    from rcbht_monitor.taxonomy.task import load_task

    states = load_task(task).states
    replays = [r for p in paths for r in load_playbacks(p, load_task(task))]
    expected = sum(len({s for v in r.state_at.values() for s in v if s in states}) + 1
                   for r in replays)
    duration = sum(float(r.t[-1] - r.t[0]) for r in replays) / rate
    deadline = time.monotonic() + (timeout or duration + 30.0)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=private_domain() if domain is None else domain)
    executor = SingleThreadedExecutor(context=ctx)
    got: list[dict] = []
    nodes = []
    try:
        listener = rclpy.create_node("rcbht_replay_listener", context=ctx)
        listener.create_subscription(DiagnosticStatus, TOPICS["verdict"],
                                     lambda st: got.append(parse_status(st)), latched(10))
        every = {"task": str(task or "")}
        nodes = [listener, *build(ctx, {
            "wrench_player": {**every, "trial": os.pathsep.join(str(p) for p in paths),
                              "rate": rate, "start_delay": 1.0, "trial_gap": 0.3},
            "primitive_segmenter": every, "behavior_composer": every,
            "anytime_composer": every, "failure_monitor": {**every, "model": model or ""}})]
        for n in nodes:
            executor.add_node(n)
        sent, linger = 0, None

        def verdicts() -> int:
            return sum(v["checkpoint"] != "alarm" for v in got)

        # after the last verdict, a short linger: an alarm may overtake it on the way
        while time.monotonic() < (linger or deadline):
            executor.spin_once(timeout_sec=0.05)
            while sent < len(got):
                yield got[sent]
                sent += 1
            if linger is None and verdicts() >= expected:
                linger = time.monotonic() + 0.3
        if verdicts() < expected:
            raise TimeoutError(f"replay: {verdicts()} of {expected} verdicts arrived in time")
    finally:
        teardown(executor, nodes, ctx)
