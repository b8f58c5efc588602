"""The README's main job: replay a SIM failure and a SIM success trial through the real node
graph on a private ROS domain, in the lowest-latency layout (the segmenter, the composer and the
monitor in one ``rcbht_container`` process, the anytime composer in another; ``--separate``:
every node a process of its own) and print every verdict and alarm as it arrives. Without the
dev data it replays synthetic trials.

Before the first trial the graph is warmed up: the demo waits until every node subscribes to
its inputs, then plays a short synthetic trial whose verdicts are not printed, so that the
latencies printed are those of a running graph, not of its first message."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from rcbht_monitor.nodes.paths import bindir as node_bindir
from rcbht_monitor.nodes.paths import monitor_params
from rcbht_monitor.nodes.verdicts import why

DEMO_TRIALS = ("SIM_HIRO_ONE_SA_ERROR_CHARAC/XX+x0.0074",
               "SIM_HIRO_ONE_SA_SUCCESS/20160911-2207-SideApproach-S")
NODES = ("primitive_segmenter", "behavior_composer", "anytime_composer", "failure_monitor")
# one process: the composer and the monitor are handed each message of the node before them
TOGETHER = ("primitive_segmenter", "behavior_composer", "failure_monitor")


def commands(bindir: Path, params: str, separate: bool = False) -> list[list[str]]:
    """The node processes to start: every node alone, or the segmenter, the composer and the
    monitor in one ``rcbht_container`` (the default layout of the launch files too)."""
    ros = ["--ros-args", "--params-file", params]
    if separate:
        return [[str(bindir / n), *ros] for n in NODES]
    alone = [n for n in NODES if n not in TOGETHER]
    return [*[[str(bindir / n), *ros] for n in alone],
            [str(bindir / "rcbht_container"), *TOGETHER, *ros]]
WARM_UP = ("WARMUP_SUCCESS", "warm-up")  # dataset, trial: its verdicts are not printed
# the fewest subscribers per topic once every node is up, every node a process: the
# segmenter's inputs, both composers' (primitives, and states with the segmenter's), the
# monitor's (processes.ready_counts: fewer on the primitives where a composer is handed them)
READY = {"trial": 1, "wrench": 1, "state": 3, "primitives": 2, "summary": 1, "prefix": 1}
QUIET = 0.5  # s without an anytime evaluation: the anytime composer has caught up


def _trials(shared: Path, tmp: Path) -> list[Path]:
    data = shared / "data" / "hiro_snap"
    if all((data / t).is_dir() for t in DEMO_TRIALS):
        return [data / t for t in DEMO_TRIALS]
    from rcbht_monitor.io.synthetic import synthetic_trial, write_trial

    print(f"dev data not found at {data}: replaying two synthetic trials from "
          "rcbht_monitor.io.synthetic instead (verdicts on them mean little)", flush=True)
    return [write_trial(synthetic_trial(kind, seed=1), tmp / "SYNTHETIC_ERROR" / kind)
            for kind in ("failure", "success")]


def _warm_up_trial(tmp: Path) -> Path:
    """A 5 s synthetic success trial (every state reached), written under ``tmp``."""
    from rcbht_monitor.io.synthetic import synthetic_trial, write_trial

    return write_trial(synthetic_trial("success", seed=0, duration=5.0), tmp.joinpath(*WARM_UP))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shared", default="../shared", help="folder holding data/hiro_snap")
    ap.add_argument("--rate", type=float, default=5.0, help="replay real-time factor")
    ap.add_argument("--separate", action="store_true",
                    help="every node a process of its own (default: the segmenter, the "
                         "composer and the monitor share one rcbht_container process)")
    ap.add_argument("--no-warm-up", action="store_true",
                    help="start the trials at once (the first verdicts then include the "
                         "graph's cold start)")
    args = ap.parse_args(argv)
    from rcbht_monitor.nodes.processes import ready_counts, stop_processes
    from rcbht_monitor.nodes.replay import private_domain

    domain = private_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("ROS_LOG_DIR", str(Path(tempfile.gettempdir()) / "rcbht_ros_log"))
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                           "ROS_LOG_DIR")})
    bindir = node_bindir()
    with tempfile.TemporaryDirectory() as tmp:
        trials = _trials(Path(args.shared), Path(tmp))
        warm = None if args.no_warm_up else _warm_up_trial(Path(tmp))
        params = str(monitor_params())
        cmds = commands(bindir, params, args.separate)
        shown = ", ".join(" ".join(Path(c[0]).name if k == 0 else c[k]
                                   for k in range(c.index("--ros-args"))) for c in cmds)
        print(f"ROS domain {domain}: starting {shown} and wrench_player", flush=True)
        procs = [subprocess.Popen(c, env=env) for c in cmds]
        try:
            ready = ready_counts(() if args.separate else TOGETHER, READY)
            return _listen(trials, warm, procs, _Player(bindir, params, env, args.rate), ready)
        finally:
            stop_processes(procs)


class _Player:
    """Starts ``wrench_player`` processes on a list of trials."""

    def __init__(self, bindir: Path, params: str, env: dict[str, str], rate: float) -> None:
        self.bindir, self.params, self.env, self.rate = bindir, params, env, rate

    def play(self, trials: Sequence[Path]) -> subprocess.Popen:
        return subprocess.Popen([str(self.bindir / "wrench_player"), "--ros-args",
                                 "--params-file", self.params,
                                 "-p", f"trial:={os.pathsep.join(map(str, trials))}",
                                 "-p", f"rate:={self.rate}"], env=self.env)


def expected_verdicts(trials: Sequence[Path]) -> int:
    """Verdicts the trials give: one per state reached, and the end."""
    from rcbht_monitor.io.loading import load_playback

    return sum(load_playback(t).states_reached() + 1 for t in trials)


class Verdicts:
    """The verdicts seen: a warm-up trial's are counted apart and not printed, the others
    printed as they arrive (as are the alarm flags once the warm-up is over)."""

    def __init__(self, warm_up_id: str | None = None, out: Callable[[str], None] = print) -> None:
        self.warm_up_id = warm_up_id
        self.out = out
        self.warm: list[dict] = []
        self.got: list[dict] = []
        self.printing = warm_up_id is None
        self.last_update = time.monotonic()  # of the last anytime evaluation (rcbht/p_failure)

    def verdict(self, v: dict) -> None:
        if v["trial"] == self.warm_up_id:
            self.warm.append(v)
            return
        self.got.append(v)
        self.out(f"verdict  {v['trial']:<54} {v['checkpoint']:<10} "
                 f"{v.get('outcome', v['verdict']).upper():<9} "
                 f"p_failure={v['p_failure']:.3f}  ({v.get('latency_ms', 0):.1f} ms){why(v)}")

    def update(self) -> None:
        """An anytime evaluation arrived."""
        self.last_update = time.monotonic()

    def quiet_for(self) -> float:
        """Seconds since the last anytime evaluation."""
        return time.monotonic() - self.last_update

    def alarm(self, on: bool) -> None:
        if self.printing:
            self.out(f"alarm    rcbht/failure_alarm = {on}")

    @staticmethod
    def count(vs: Sequence[dict]) -> int:
        """Checkpoint verdicts among ``vs`` (anytime alarms not counted)."""
        return sum(v["checkpoint"] != "alarm" for v in vs)


def _spin_until(ex, done: Callable[[], bool], procs: Sequence[subprocess.Popen],
                timeout: float) -> bool:
    """Spin until ``done()``.

    Returns:
        False on timeout.

    Raises:
        RuntimeError: a node process exited with an error.
    """
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            return False
        ex.spin_once(timeout_sec=0.1)
        if any(p.poll() not in (None, 0) for p in procs):
            raise RuntimeError("a node exited with an error; see its output above")
    return True


def _warm_up(ex, node, seen: Verdicts, warm: Path, procs: list[subprocess.Popen],
             player: _Player, ready: dict[str, int]) -> bool:
    """Wait for the graph's subscriptions (``ready``: the fewest subscribers per topic), then
    play ``warm`` and wait for its verdicts and for the anytime composer to catch up (no
    evaluation for ``QUIET`` s)."""
    from rcbht_monitor.nodes.processes import wait_for_graph

    t0 = time.monotonic()
    waited = wait_for_graph(node, ready=ready)
    if waited is None:
        print("the nodes did not all subscribe within 30 s", file=sys.stderr)
        return False
    want = expected_verdicts([warm])
    procs.append(player.play([warm]))
    if not _spin_until(ex, lambda: seen.count(seen.warm) >= want, procs, 60):
        print(f"warm-up: {seen.count(seen.warm)} of {want} verdicts in 60 s", file=sys.stderr)
        return False
    _spin_until(ex, lambda: procs[-1].poll() is not None and seen.quiet_for() > QUIET,
                procs, 30)
    print(f"graph warmed up in {time.monotonic() - t0:.1f} s (subscriptions matched after "
          f"{waited:.1f} s, then a {warm.name} trial, not shown)", flush=True)
    return True


def _listen(trials: list[Path], warm: Path | None, procs: list[subprocess.Popen],
            player: _Player, ready: dict[str, int]) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Bool, String

    from rcbht_monitor.nodes.qos import latched, reliable
    from rcbht_monitor.nodes.topics import TOPICS
    from rcbht_monitor.nodes.verdicts import parse_status

    expected = expected_verdicts(trials)
    seen = Verdicts(None if warm is None else "/".join(WARM_UP),
                    lambda line: print(line, flush=True))
    rclpy.init(domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("rcbht_demo")
    node.create_subscription(DiagnosticStatus, TOPICS["verdict"],
                             lambda st: seen.verdict(parse_status(st)), latched(10))
    node.create_subscription(Bool, TOPICS["alarm"], lambda b: seen.alarm(b.data), latched(1))
    node.create_subscription(String, TOPICS["p_failure"], lambda _: seen.update(), reliable(100))
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        if warm is not None and not _warm_up(ex, node, seen, warm, procs, player, ready):
            return 1
        seen.printing = True
        procs.append(player.play(trials))
        _spin_until(ex, lambda: seen.count(seen.got) >= expected, procs, 120)
    except RuntimeError as exc:
        print(exc, file=sys.stderr)
        return 1
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown()
    print(f"{seen.count(seen.got)} of {expected} verdicts received; stopping the nodes",
          flush=True)
    return 0 if seen.count(seen.got) == expected else 1


if __name__ == "__main__":
    raise SystemExit(main())
