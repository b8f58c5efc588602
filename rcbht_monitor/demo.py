"""The README's main job: replay a SIM failure and a SIM success trial through the real node
graph (player, segmenter, composer, anytime composer, monitor: separate processes on a private
ROS domain) and print every verdict and alarm as it arrives. Without the dev data it replays
synthetic trials."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DEMO_TRIALS = ("SIM_HIRO_ONE_SA_ERROR_CHARAC/XX+x0.0074",
               "SIM_HIRO_ONE_SA_SUCCESS/20160911-2207-SideApproach-S")
NODES = ("primitive_segmenter", "behavior_composer", "anytime_composer", "failure_monitor")


def _trials(shared: Path, tmp: Path) -> list[Path]:
    data = shared / "data" / "hiro_snap"
    if all((data / t).is_dir() for t in DEMO_TRIALS):
        return [data / t for t in DEMO_TRIALS]
    from rcbht_monitor.io.synthetic import synthetic_trial, write_trial

    print(f"dev data not found at {data}: replaying two synthetic trials from "
          "rcbht_monitor.io.synthetic instead (verdicts on them mean little)", flush=True)
    return [write_trial(synthetic_trial(kind, seed=1), tmp / "SYNTHETIC_ERROR" / kind)
            for kind in ("failure", "success")]


def _params() -> str:
    src = Path(__file__).resolve().parents[1] / "config" / "monitor.yaml"
    if src.is_file():
        return str(src)
    from ament_index_python.packages import get_package_share_directory

    return os.path.join(get_package_share_directory("rcbht_monitor"), "config", "monitor.yaml")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--shared", default="../shared", help="folder holding data/hiro_snap")
    ap.add_argument("--rate", type=float, default=5.0, help="replay real-time factor")
    args = ap.parse_args(argv)
    from rcbht_monitor.replay import private_domain
    from rcbht_monitor.ros_bench import stop_processes

    domain = private_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("ROS_LOG_DIR", str(Path(tempfile.gettempdir()) / "rcbht_ros_log"))
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                           "ROS_LOG_DIR")})
    bindir = Path(sys.executable).parent
    with tempfile.TemporaryDirectory() as tmp:
        trials = _trials(Path(args.shared), Path(tmp))
        params = _params()
        print(f"ROS domain {domain}: starting {', '.join(NODES)} and wrench_player as separate "
              "processes", flush=True)
        procs = [subprocess.Popen([str(bindir / n), "--ros-args", "--params-file", params],
                                  env=env) for n in NODES]
        try:
            return _listen(trials, procs, bindir, params, env, args.rate)
        finally:
            stop_processes(procs)


def _listen(trials, procs, bindir, params, env, rate) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Bool

    from rcbht_monitor.bags import load_replay
    from rcbht_monitor.nodes.common import TOPICS, latched
    from rcbht_monitor.replay import parse_status

    expected = sum(len({s for v in load_replay(t).state_at.values() for s in v}) + 1
                   for t in trials)
    rclpy.init(domain_id=int(env["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("rcbht_demo")
    got: list[dict] = []

    def on_verdict(st) -> None:
        v = parse_status(st)
        got.append(v)
        why = f"  why: {v['failure_class']}" if v["failure_class"] else ""
        if v["checkpoint"] == "alarm":
            why = f"  anytime alarm at t={v['t']:.2f} s, inside the state"
        print(f"verdict  {v['trial']:<54} {v['checkpoint']:<10} {v['verdict'].upper():<8} "
              f"p_failure={v['p_failure']:.3f}  ({v.get('latency_ms', 0):.1f} ms){why}",
              flush=True)

    node.create_subscription(DiagnosticStatus, TOPICS["verdict"], on_verdict, latched(10))
    node.create_subscription(Bool, TOPICS["alarm"], lambda b: print(
        f"alarm    rcbht/failure_alarm = {b.data}", flush=True), latched(1))
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    player = subprocess.Popen([str(bindir / "wrench_player"), "--ros-args", "--params-file",
                               params, "-p", f"trial:={os.pathsep.join(map(str, trials))}",
                               "-p", f"rate:={rate}"], env=env)
    procs.append(player)
    deadline = time.monotonic() + 120
    def verdicts() -> int:
        return sum(v["checkpoint"] != "alarm" for v in got)

    try:
        while verdicts() < expected and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
            if any(p.poll() not in (None, 0) for p in procs):
                print("a node exited with an error; see its output above", file=sys.stderr)
                return 1
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown()
    print(f"{verdicts()} of {expected} verdicts received; stopping the nodes", flush=True)
    return 0 if verdicts() == expected else 1


if __name__ == "__main__":
    raise SystemExit(main())
