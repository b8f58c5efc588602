"""Soak: an hour of 1 kHz wrench through the node graph (processes), then a report.

The dev trials are replayed back to back at ``--rate`` (5: the 200 Hz data as 1 kHz), the
whole list ``--repeat`` times (one pass over the 374 dev trials is 588 134 samples, so 6
passes are 59 minutes of 1 kHz data). Reports as JSON: samples published vs encoded, verdicts
vs started states (+ ends), whether every verdict and alarm equals `rcbht predict`, CPU, and
each node's RSS at the start, every ``--memory-every`` s and at the end, and
``latency_target``: whether the state -> verdict p99 is within ``--target-p99-ms`` (5). Exit
status 0 when nothing was lost, every verdict arrived and equals predict (the latency is
reported, not a pass condition: it depends on the machine).

    .venv/bin/python benchmarks/soak.py ../shared/data/hiro_snap --repeat 6        # ~65 min
    .venv/bin/python benchmarks/soak.py ../shared/data/hiro_snap --trials 8 --repeat 2  # ~1 min
    .venv/bin/python benchmarks/soak.py ../shared/data/hiro_snap --repeat 1   # one pass, ~11 min
    .venv/bin/python benchmarks/soak.py ../shared/data/hiro_snap --repeat 1 --realtime 50
                                # the state path on SCHED_FIFO (--separate: a process each)
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository: benchmarks.*


def memory_summary(memory: list[dict]) -> dict:
    """Per node (MiB): RSS at launch, once warm (after the first trial's end verdict), at the
    end, the maximum, and the growth from warm to the end."""
    nodes = [k for k in memory[0] if k != "t"]
    warm = next((k for k, m in enumerate(memory) if m.get("warm")), 0)
    out = {}
    for n in nodes:
        series = [m[n] for m in memory[warm:] if n in m]
        out[n] = {"launch": memory[0][n], "warm": series[0], "end": series[-1],
                  "max": max(series), "growth": round(series[-1] - series[0], 1)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("data", help="dataset folder or a folder of datasets")
    ap.add_argument("--trials", type=int, default=0, help="trials per pass (0 = all)")
    ap.add_argument("--repeat", type=int, default=6, help="passes over the trials (default 6)")
    ap.add_argument("--rate", type=float, default=5.0, help="replay rate (default 5 = 1 kHz)")
    ap.add_argument("--memory-every", type=float, default=30.0, help="s between RSS samples")
    ap.add_argument("--domain", type=int, default=220, help="ROS domain (tests use 110-209)")
    ap.add_argument("--out", help="also write the JSON report (with the RSS series) here")
    ap.add_argument("--target-p99-ms", type=float, default=5.0,
                    help="the state -> verdict p99 reported against (default 5 ms)")
    from benchmarks.ros_graph import add_layout_arguments

    add_layout_arguments(ap)
    args = ap.parse_args(argv)
    from benchmarks.offline import machine
    from benchmarks.ros_graph import compare, layout, pick, run_graph
    from rcbht_monitor.io.trials import load_trial
    from rcbht_monitor.learn.bundle import load_bundle

    os.environ.setdefault("ROS_LOG_DIR", "/tmp/rcbht_ros_log")
    trials = pick(Path(args.data), args.trials)
    bundle = load_bundle()
    want = [v for t in trials for v in bundle.predict_trial(load_trial(t))] * args.repeat
    r = run_graph(trials, args.rate, args.domain, memory_every=args.memory_every,
                  repeat=args.repeat, alarms=sum(v["checkpoint"] == "alarm" for v in want),
                  **layout(args))
    r.update(compare(r.pop("got"), want))
    r["samples_of_1khz_minutes"] = round(r["samples_published"] / 1000 / 60, 1)
    r["memory_summary_mib"] = memory_summary(r["memory_mib"])
    p99 = r["latency_ms"]["p99"]
    r["latency_target"] = {"p99_ms": args.target_p99_ms, "measured_p99_ms": p99,
                           "met": p99 is not None and p99 <= args.target_p99_ms}
    full = {"model_sha256": bundle.file_sha256, "machine": machine(), "repeat": args.repeat,
            "realtime_priority": args.realtime, "together": args.together, **r}
    if args.out:
        Path(args.out).write_text(json.dumps(full, indent=1))
    short = {k: v for k, v in full.items() if k != "memory_mib"}
    print(json.dumps(short, indent=1))
    ok = (r["lost_samples"] == 0 and r["verdicts"] == r["expected_verdicts"]
          and r["verdicts_equal_predict"] and not r["node_died"])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
