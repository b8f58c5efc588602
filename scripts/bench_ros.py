"""ROS 2 benchmark: the node graph as separate processes, replaying dev trials.

Measures, per replay rate: samples published vs samples encoded (lost), the wall latency from
the state message to its verdict (p50, p99), CPU of each process, and whether every verdict
equals `rcbht predict` for the same trial and model. Prints JSON.

    .venv/bin/python scripts/bench_ros.py ../shared/data/hiro_snap --rates 1 5 --trials 12
    .venv/bin/python scripts/bench_ros.py ../shared/data/hiro_snap --rates 5 --trials 0   # all
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
NODES = ("primitive_segmenter", "behavior_composer", "failure_monitor")
KEYS = ("trial", "checkpoint", "verdict", "p_failure", "failure_class")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pick(root: Path, n: int) -> list[Path]:
    from rcbht_monitor.trials import find_trials

    found, _ = find_trials(root)
    if n <= 0 or n >= len(found):
        return found
    by_ds: dict[str, list[Path]] = {}
    for f in found:
        by_ds.setdefault(f.parent.name, []).append(f)
    per = max(1, n // len(by_ds))
    return [f for fs in by_ds.values() for f in fs[:: max(1, len(fs) // per)][:per]]


def run_rate(trials: list[Path], rate: float, domain: int) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from rcbht_monitor.bags import load_replay
    from rcbht_monitor.nodes.common import TOPICS, latched, reliable
    from rcbht_monitor.replay import parse_status

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    params = str(ROOT / "config" / "monitor.yaml")
    bindir = Path(sys.executable).parent
    procs = {n: subprocess.Popen([str(bindir / n), "--ros-args", "--params-file", params],
                                 env=env, stderr=subprocess.DEVNULL) for n in NODES}
    replays = [load_replay(t) for t in trials]
    expected = sum(len({s for v in r.state_at.values() for s in v}) + 1 for r in replays)
    published = sum(len(r.t) for r in replays)
    rclpy.init(domain_id=domain)
    node = rclpy.create_node("rcbht_bench")
    got, checkpoints = [], []
    node.create_subscription(DiagnosticStatus, TOPICS["verdict"],
                             lambda st: got.append(parse_status(st)), latched(10))
    node.create_subscription(String, TOPICS["primitives"], lambda m: checkpoints.append(
        json.loads(m.data)) if '"checkpoint"' in m.data[:60] else None, reliable())
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    time.sleep(1.0)
    cpu0 = {n: cpu_seconds(p.pid) for n, p in procs.items()}
    t0 = time.monotonic()
    player = subprocess.Popen([str(bindir / "wrench_player"), "--ros-args", "--params-file",
                               params, "-p", f"trial:={os.pathsep.join(map(str, trials))}",
                               "-p", f"rate:={rate}", "-p", "trial_gap:=0.2"], env=env,
                              stderr=subprocess.DEVNULL)
    duration = sum(float(r.t[-1]) for r in replays) / rate
    deadline = t0 + duration + 60
    while len(got) < expected and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
        if player.poll() is not None and not hasattr(player, "cpu"):
            player.cpu = 0.0
    wall = time.monotonic() - t0
    cpu = {n: round(100 * (cpu_seconds(p.pid) - cpu0[n]) / wall, 1) for n, p in procs.items()}
    for p in [*procs.values(), player]:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in [*procs.values(), player]:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    encoded = sum(c["n_samples"] for c in checkpoints if c.get("checkpoint") == "end")
    lost = [f for c in checkpoints for f in c.get("flags", []) if f.startswith("samples-lost")]
    # a verdict closed by the next state's message, and the trial's last two (last state and
    # end), which wait `end_hold` for stragglers after the end message
    last = {}
    for k, v in enumerate(got):
        last.setdefault(v["trial"], []).append(k)
    tail = {k for ks in last.values() for k in ks[-2:]}
    lat = np.array([v["latency_ms"] for k, v in enumerate(got)
                    if "latency_ms" in v and k not in tail])
    end_lat = np.array([got[k]["latency_ms"] for k in tail if "latency_ms" in got[k]])
    return {"rate": rate, "sample_rate_hz": 200 * rate, "trials": len(trials),
            "verdicts": len(got), "expected_verdicts": expected,
            "samples_published": published, "samples_encoded": encoded,
            "lost_samples": published - encoded, "loss_flags": lost,
            "latency_ms": {"p50": round(float(np.percentile(lat, 50)), 2) if len(lat) else None,
                           "p99": round(float(np.percentile(lat, 99)), 2) if len(lat) else None,
                           "max": round(float(lat.max()), 2) if len(lat) else None},
            "end_latency_ms": {"p50": round(float(np.percentile(end_lat, 50)), 2)
                               if len(end_lat) else None},
            "cpu_percent_of_a_core": cpu, "wall_s": round(wall, 1), "got": got}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("data", help="dataset folder or a folder of datasets")
    ap.add_argument("--rates", type=float, nargs="+", default=[1.0, 5.0])
    ap.add_argument("--trials", type=int, default=12, help="trials (0 = all)")
    ap.add_argument("--domain", type=int, default=150)
    args = ap.parse_args()
    from rcbht_monitor.model import load_bundle
    from rcbht_monitor.trials import load_trial

    os.environ.setdefault("ROS_LOG_DIR", "/tmp/rcbht_ros_log")
    trials = pick(Path(args.data), args.trials)
    bundle = load_bundle()
    want = [{k: v[k] for k in KEYS} for t in trials for v in bundle.predict_trial(load_trial(t))]
    results = []
    for k, rate in enumerate(args.rates):
        r = run_rate(trials, rate, args.domain + k)
        got = r.pop("got")
        r["verdicts_equal_predict"] = [{k2: v[k2] for k2 in KEYS} for v in got] == want
        results.append(r)
    print(json.dumps({"model_sha256": bundle.file_sha256, "runs": results}, indent=1))
    return 0 if all(r["verdicts_equal_predict"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
