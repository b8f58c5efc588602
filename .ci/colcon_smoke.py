"""Prove a colcon install space works: run with its setup script sourced (.ci/colcon_check.sh).

Writes two synthetic trials (rcbht_monitor.io.synthetic, no recorded data needed), then, with the
executables of ``<install>/rcbht_monitor/lib/rcbht_monitor``:

1. ``rcbht predict --json``: the offline verdicts;
2. ``rcbht replay --json``: the node graph in one process, over DDS: the same verdicts;
3. unless ``--quick``: ``primitive_segmenter``, ``behavior_composer``, ``anytime_composer`` and
   ``failure_monitor`` as separate processes with the installed ``config/monitor.yaml``, fed by
   ``wrench_player``; the verdicts a listener here receives: the same again.

Exit 0 when all agree; every process started here is stopped (SIGINT, then SIGKILL).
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

PACKAGE = "rcbht_monitor"
# the fewest subscribers per topic once every node of the graph listens (as
# rcbht_monitor.nodes.demo waits for them)
READY = {"trial": 1, "wrench": 1, "state": 3, "primitives": 2, "summary": 1, "prefix": 1}
NODES = ("primitive_segmenter", "behavior_composer", "anytime_composer", "failure_monitor")
KEYS = ("trial", "checkpoint", "verdict", "p_failure", "failure_class")


def split(rows: list[dict]) -> tuple[list[dict], list[dict]]:
    """(verdicts, alarms) in the ``rcbht predict`` schema, each in arrival order (an alarm and
    the verdict beside it come on two topics: their order over DDS is not fixed)."""
    return ([{k: v[k] for k in KEYS} for v in rows if v["checkpoint"] != "alarm"],
            [{k: v[k] for k in (*KEYS, "t")} for v in rows if v["checkpoint"] == "alarm"])


def fail(msg: str) -> None:
    print(f"colcon smoke: FAILED: {msg}", file=sys.stderr, flush=True)
    sys.exit(1)


def run_json(cmd: list[str], timeout: float) -> list[dict]:
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        fail(f"{' '.join(cmd)} exited {proc.returncode}:\n{proc.stdout[-2000:]}"
             f"\n{proc.stderr[-3000:]}")
    rows = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    print(f"  {Path(cmd[0]).name} {cmd[1]}: {len(rows)} records in "
          f"{time.monotonic() - t0:.1f} s", flush=True)
    return rows


def stop(procs: dict[str, subprocess.Popen]) -> dict[str, int | None]:
    """SIGINT each process still running; wait 5 s; kill the stragglers. Their exit codes."""
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    codes: dict[str, int | None] = {}
    for name, p in procs.items():
        try:
            codes[name] = p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
            codes[name] = None  # killed: no exit 5 s after SIGINT
    return codes


def separate_processes(lib: Path, params: Path, trials: list[Path], want: list[dict],
                       rate: float, logs: Path) -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from rcbht_monitor.nodes.processes import wait_for_graph
    from rcbht_monitor.nodes.qos import latched
    from rcbht_monitor.nodes.spinning import teardown
    from rcbht_monitor.nodes.topics import TOPICS
    from rcbht_monitor.nodes.verdicts import parse_status

    domain = int(os.environ["ROS_DOMAIN_ID"])
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    ex = SingleThreadedExecutor(context=ctx)
    node = rclpy.create_node("colcon_smoke_listener", context=ctx)
    got: list[dict] = []
    node.create_subscription(DiagnosticStatus, TOPICS["verdict"],
                             lambda st: got.append(parse_status(st)), latched(10))
    ex.add_node(node)
    ros = ["--ros-args", "--params-file", str(params)]
    procs: dict[str, subprocess.Popen] = {}
    logs.mkdir(parents=True, exist_ok=True)

    def spawn(name: str, *extra: str) -> None:
        with open(logs / f"{name}.log", "w") as out:
            procs[name] = subprocess.Popen([str(lib / name), *ros, *extra], stdout=out,
                                           stderr=subprocess.STDOUT)

    t0 = time.monotonic()
    try:
        for name in NODES:
            spawn(name)
        # a node still starting when the player plays would see a fragment of the first trial
        waited = wait_for_graph(node, timeout=60, ready=READY)
        if waited is None:
            raise TimeoutError("the nodes did not subscribe to their inputs in 60 s")
        time.sleep(1.0)  # their discovery of each other may trail this view of it
        print(f"  separate processes: graph ready after {waited:.1f} s", flush=True)
        spawn("wrench_player", "-p", f"trial:={os.pathsep.join(map(str, trials))}",
              "-p", f"rate:={rate}")
        end = time.monotonic() + 90
        while len(got) < len(want) and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
            dead = [n for n, p in procs.items() if p.poll() not in (None, 0)]
            if dead:
                break
        end = time.monotonic() + 0.5  # an alarm may trail the last verdict
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        player_done = procs["wrench_player"].poll() == 0 or (
            procs["wrench_player"].wait(timeout=10) == 0)
    except (subprocess.TimeoutExpired, TimeoutError) as e:
        print(f"  {e}", flush=True)
        player_done = False
    finally:
        results = stop(procs)
        teardown(ex, [node], ctx)
    print(f"  separate processes ({', '.join(procs)}): {len(got)} records in "
          f"{time.monotonic() - t0:.1f} s", flush=True)
    bad = {n: c for n, c in results.items() if c != 0}
    if split(got) != split(want) or bad or not player_done:
        text = "\n".join(f"--- {n} (exit {c}):\n{(logs / f'{n}.log').read_text()[-1500:]}"
                         for n, c in results.items())
        fail(f"separate processes: {len(got)} records, predict gave {len(want)}; "
             f"got {split(got)}\nwant {split(want)}\n{text}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--install", required=True, type=Path, help="colcon install base")
    ap.add_argument("--work", required=True, type=Path, help="folder for the trials")
    ap.add_argument("--expect-under", type=Path,
                    help="rcbht_monitor must be imported from below this folder")
    ap.add_argument("--compiled", choices=("yes", "no"), help="the mypyc build must (not) run")
    ap.add_argument("--quick", action="store_true", help="no separate-process graph")
    ap.add_argument("--rate", type=float, default=5.0, help="replay real-time factor")
    args = ap.parse_args()

    import rcbht_monitor
    from rcbht_monitor import taxonomy
    from rcbht_monitor.io.synthetic import synthetic_trial, write_trial

    where = Path(rcbht_monitor.__file__).resolve()
    under = (args.expect_under or args.install).resolve()
    print(f"  rcbht_monitor from {where.parent} (compiled taxonomy: {taxonomy.COMPILED})")
    if under not in where.parents:
        fail(f"rcbht_monitor was imported from {where}, not from below {under}")
    if args.compiled and (args.compiled == "yes") != taxonomy.COMPILED:
        fail(f"compiled taxonomy layers running: {taxonomy.COMPILED}, expected {args.compiled}")

    prefix = args.install / PACKAGE
    lib = prefix / "lib" / PACKAGE
    params = prefix / "share" / PACKAGE / "config" / "monitor.yaml"
    for f in (lib / "rcbht", lib / "failure_monitor", params):
        if not f.is_file():
            fail(f"not installed: {f}")
    trials = [write_trial(synthetic_trial("success", seed=1),
                          args.work / "SYNTHETIC_SUCCESS" / "success-1"),
              write_trial(synthetic_trial("failure", seed=2),
                          args.work / "SYNTHETIC_ERROR" / "failure-2")]
    want = run_json([str(lib / "rcbht"), "predict", "--json", *map(str, trials)], 120)
    verdicts = [v for v in want if v["checkpoint"] != "alarm"]
    if not verdicts or {v["verdict"] for v in verdicts} - {"success", "failure"}:
        fail(f"rcbht predict gave no usable verdicts: {want}")
    got = run_json([str(lib / "rcbht"), "replay", "--json", "--rate", str(args.rate),
                    *map(str, trials)], 180)
    if split(got) != split(want):
        fail(f"rcbht replay differs from rcbht predict:\n{split(got)}\n{split(want)}")
    if not args.quick:
        separate_processes(lib, params, trials, want, args.rate, args.work / "logs")
    print(f"  {len(verdicts)} verdicts, {len(want) - len(verdicts)} alarms: replay "
          f"{'and separate processes ' if not args.quick else ''}equal predict", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
