"""ROS 2 benchmark: the node graph as processes (the launch files' layout unless told
otherwise), replaying dev trials.

Measures, per replay rate: samples published vs samples encoded (lost), the wall latency from
the state message to its verdict (p50, p99) and from a prefix to its anytime alarm, CPU of
each process, and whether every verdict and alarm equals `rcbht predict` for the same trial
and model. Prints JSON.

    .venv/bin/python benchmarks/latency.py ../shared/data/hiro_snap --rates 1 5 --trials 12
    .venv/bin/python benchmarks/latency.py ../shared/data/hiro_snap --rates 5 --trials 0   # all
    .venv/bin/python benchmarks/latency.py ../shared/data/hiro_snap --realtime 50  # SCHED_FIFO
    .venv/bin/python benchmarks/latency.py ../shared/data/hiro_snap --separate  # a process each
    .venv/bin/python benchmarks/latency.py ../shared/data/hiro_snap --together behavior_composer \
        failure_monitor                                       # only these two in one process
    .venv/bin/python benchmarks/latency.py ../shared/data/hiro_snap --sensor-rate 1000 --rates 1 \
        --floor                 # and the CPU of an rclpy node that takes the input, does nothing
    .venv/bin/python benchmarks/latency.py ../shared/data/hiro_snap --sensor-rate 1000 --rates 1
                                # real 1 kHz input: the trials interpolated, noise added
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository: benchmarks.*


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("data", help="dataset folder or a folder of datasets")
    ap.add_argument("--rates", type=float, nargs="+", default=[1.0, 5.0])
    ap.add_argument("--trials", type=int, default=12, help="trials (0 = all)")
    ap.add_argument("--domain", type=int, default=214, help="ROS domain (tests use 110-209)")
    ap.add_argument("--sensor-rate", type=float, metavar="HZ",
                    help="play the trials as a sensor at HZ would have recorded them "
                         "(rcbht_monitor.io.synthetic.at_rate: interpolated, noise added; "
                         "written to a temporary folder), e.g. 1000")
    ap.add_argument("--floor", action="store_true",
                    help="also run an rclpy node that takes the wrench and states and does "
                         "nothing (benchmarks/empty_node.py): the floor of the nodes' CPU")
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME:=VALUE",
                    help="node parameters, e.g. eval_period:=0.0 (no anytime evaluation)")
    from benchmarks.ros_graph import add_layout_arguments

    add_layout_arguments(ap)
    args = ap.parse_args()
    from benchmarks.offline import machine
    from benchmarks.ros_graph import compare, layout, pick, run_graph
    from rcbht_monitor.io.trials import load_trial
    from rcbht_monitor.learn.bundle import load_bundle

    os.environ.setdefault("ROS_LOG_DIR", "/tmp/rcbht_ros_log")
    trials = pick(Path(args.data), args.trials)
    if args.sensor_rate:
        trials = at_sensor_rate(trials, args.sensor_rate)
    bad = [item for item in args.set if ":=" not in item]
    if bad:
        ap.error(f"--set takes NAME:=VALUE items, got {bad}")
    params = dict(item.split(":=", 1) for item in args.set)
    bundle = load_bundle(params.get("model") or None)
    anytime = float(params.get("eval_period", 0.1)) > 0
    want = [v for t in trials for v in bundle.predict_trial(load_trial(t), anytime=anytime)]
    n_alarms = sum(v["checkpoint"] == "alarm" for v in want)
    results = []
    for k, rate in enumerate(args.rates):
        r = run_graph(trials, rate, args.domain + k, extra=args.set, alarms=n_alarms,
                      floor=args.floor, **layout(args))
        r.update(compare(r.pop("got"), want))
        r.pop("memory_mib")
        results.append(r)
    print(json.dumps({"model_sha256": bundle.file_sha256, "machine": machine(),
                      "parameters": args.set, "sensor_rate_hz": args.sensor_rate or 200.0,
                      "realtime_priority": args.realtime, "together": args.together,
                      "runs": results}, indent=1))
    return 0 if all(r["verdicts_equal_predict"] for r in results) else 1


def at_sensor_rate(trials: list[Path], rate: float) -> list[Path]:
    """The trials as recorded by a sensor at ``rate`` Hz, written as trial folders into a
    temporary folder (removed at exit)."""
    import atexit
    import shutil
    import tempfile

    from rcbht_monitor.io.synthetic import at_rate, write_trial
    from rcbht_monitor.io.trials import load_trial

    tmp = Path(tempfile.mkdtemp(prefix="rcbht_rate_"))
    atexit.register(shutil.rmtree, tmp, True)
    out = []
    for k, folder in enumerate(trials):
        trial = load_trial(folder)
        out.append(write_trial(at_rate(trial, rate, seed=k), tmp / trial.dataset / trial.name))
    return out


if __name__ == "__main__":
    sys.exit(main())
