"""The node graph as separate processes, replaying trials, measured from outside.

Used by ``benchmarks/latency.py`` (latency, CPU, loss, verdicts equal ``rcbht predict``) and
``benchmarks/soak.py`` (the same for an hour of data, with the memory of every node over time).
Needs rclpy; the nodes are the installed console scripts.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rcbht_monitor.nodes.paths import bindir as node_bindir
from rcbht_monitor.nodes.paths import monitor_params
from rcbht_monitor.nodes.processes import ready_counts, stop_processes, wait_for_graph

FLOOR = "empty rclpy node (floor)"  # benchmarks/empty_node.py
NODES = ("primitive_segmenter", "behavior_composer", "anytime_composer", "failure_monitor")
STATE_PATH = ("primitive_segmenter", "behavior_composer", "failure_monitor")
KEYS = ("trial", "checkpoint", "verdict", "p_failure", "failure_class", "outcome", "novelty",
        "uncertain_reason", "decision")
PARAMS = monitor_params()


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_mib(pid: int) -> float:
    """Resident memory of a process, MiB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return round(int(line.split()[1]) / 1024, 1)
    return float("nan")


def pick(root: Path, n: int) -> list[Path]:
    """``n`` trials spread over the datasets under ``root`` (all of them for ``n <= 0``)."""
    from rcbht_monitor.io.trials import find_trials

    found, _ = find_trials(root)
    if n <= 0 or n >= len(found):
        return found
    by_ds: dict[str, list[Path]] = {}
    for f in found:
        by_ds.setdefault(f.parent.name, []).append(f)
    per = max(1, n // len(by_ds))
    return [f for fs in by_ds.values() for f in fs[:: max(1, len(fs) // per)][:per]]


def _pct(a: Sequence[float], q: float) -> float | None:
    return round(float(np.percentile(a, q)), 2) if len(a) else None


def run_graph(trials: Sequence[Path], rate: float, domain: int, params: Path = PARAMS,
              memory_every: float = 0.0, extra: Sequence[str] = (), repeat: int = 1,
              alarms: int = 0, per_node: dict[str, Sequence[str]] | None = None,
              together: Sequence[str] = (), floor: bool = False) -> dict:
    """Start the processing nodes, then the player on ``trials`` (``repeat`` times over); collect
    every verdict, alarm and end checkpoint until all verdicts and ``alarms`` alarms arrived
    (the anytime composer may lag behind on long trials); stop everything.
    ``memory_every`` > 0 samples each node's RSS that often (s). ``extra``: more
    ``-p name:=value`` for the nodes; ``per_node``: more for some of them, by node name;
    ``together``: nodes hosted in one ``rcbht_container`` process (named ``a+b``);
    ``floor``: also an rclpy node that takes the inputs and does nothing
    (``benchmarks/empty_node.py``), whose CPU is the floor of the nodes'."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    from benchmarks.offline import cpu_probe_ms
    from rcbht_monitor.io.loading import load_playback
    from rcbht_monitor.nodes.qos import latched, reliable
    from rcbht_monitor.nodes.topics import TOPICS
    from rcbht_monitor.nodes.verdicts import parse_status

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    bindir = node_bindir()
    node_args = ["--ros-args", "--params-file", str(params), *[a for p in extra for a in
                                                               ("-p", p)]]
    own = [a for n, ps in (per_node or {}).items() for p in ps for a in ("-p", f"{n}:{p}")]
    groups = [[n] for n in NODES if n not in together] + ([list(together)] if together else [])
    procs = {"+".join(g): subprocess.Popen(
        [str(bindir / g[0]), *node_args, *own] if len(g) == 1 else
        [str(bindir / "rcbht_container"), *g, *node_args, *own],
        env=env, stderr=subprocess.DEVNULL) for g in groups}
    if floor:
        procs[FLOOR] = subprocess.Popen(
            [sys.executable, str(Path(__file__).with_name("empty_node.py")), "--ros-args"],
            env=env, stderr=subprocess.DEVNULL)
    expected, published, encodable, duration = 0, 0, 0, 0.0
    for t in trials:  # one at a time: an hour of trials does not fit in memory at once
        r = load_playback(t)
        expected += r.states_reached() + 1
        published += len(r.t)
        encodable += samples_at_period(r)
        duration += float(r.t[-1]) / rate
    expected, published, duration = expected * repeat, published * repeat, duration * repeat
    encodable *= repeat
    rclpy.init(args=[], domain_id=domain)  # not sys.argv: its NAME:=VALUE would be remaps
    node = rclpy.create_node("rcbht_bench")
    got: list[dict] = []
    ends: list[dict] = []
    node.create_subscription(DiagnosticStatus, TOPICS["verdict"],
                             lambda st: got.append(parse_status(st)), latched(10))

    def on_primitive(raw: bytes) -> None:
        if b'"checkpoint": "end"' in raw:  # cheap test first, on the bytes: most are primitives
            d = json.loads(deserialize_message(raw, String).data)
            if d.get("checkpoint") == "end":
                ends.append({"n_samples": d["n_samples"], "flags": d.get("flags", [])})

    node.create_subscription(String, TOPICS["primitives"], on_primitive, reliable(), raw=True)
    try:  # the listener must steal as little CPU from the nodes as it can
        from rclpy.experimental import EventsExecutor

        ex = EventsExecutor()
    except ImportError:
        ex = SingleThreadedExecutor()
    ex.add_node(node)
    probe = [cpu_probe_ms()]
    ready = wait_for_graph(node, ready=ready_counts(together))
    time.sleep(1.0)  # the nodes' own discovery of each other may trail this view of it
    cpu0 = {n: cpu_seconds(p.pid) for n, p in procs.items()}
    memory = [{"t": 0.0, **{n: rss_mib(p.pid) for n, p in procs.items()}}]
    t0 = time.monotonic()
    player = subprocess.Popen([str(bindir / "wrench_player"), "--ros-args", "--params-file",
                               str(params), "-p", f"trial:={os.pathsep.join(map(str, trials))}",
                               "-p", f"rate:={rate}", "-p", "trial_gap:=0.2",
                               "-p", f"repeat:={repeat}"], env=env,
                              stderr=subprocess.DEVNULL)
    listener_cpu0 = time.process_time()
    deadline = t0 + duration + 60 + 0.3 * len(trials) * repeat
    next_mem = t0 + memory_every

    def verdicts() -> int:
        return sum(v["checkpoint"] != "alarm" for v in got)

    def alarmed() -> int:
        return len(got) - verdicts()

    died, warm = None, False
    while (verdicts() < expected or alarmed() < alarms) and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
        if memory_every and not warm and any(v["checkpoint"] == "end" for v in got):
            warm = True  # the first trial is through: every code path has run once
            memory.append({"t": round(time.monotonic() - t0, 1), "warm": True,
                           **{n: rss_mib(p.pid) for n, p in procs.items()}})
        if memory_every and time.monotonic() >= next_mem:
            next_mem += memory_every
            memory.append({"t": round(time.monotonic() - t0, 1),
                           **{n: rss_mib(p.pid) for n, p in procs.items()}})
        died = died or next((n for n, p in procs.items() if p.poll() is not None), None)
        if died:
            break
    end_wait = time.monotonic() + 0.5  # an alarm may overtake its neighbour verdict
    while time.monotonic() < end_wait:
        ex.spin_once(timeout_sec=0.05)
    wall = time.monotonic() - t0
    cpu = {n: round(100 * (cpu_seconds(p.pid) - cpu0[n]) / wall, 1)
           for n, p in procs.items() if p.poll() is None}
    cpu["listener (this benchmark)"] = round(100 * (time.process_time() - listener_cpu0) / wall, 1)
    memory.append({"t": round(wall, 1), **{n: rss_mib(p.pid) for n, p in procs.items()
                                           if p.poll() is None}})
    stop_processes([*procs.values(), player])
    probe.append(cpu_probe_ms())
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    out = _report(got, ends, expected, (published, encodable), rate, len(trials), cpu, wall,
                  memory, died)
    out["sample_rate_hz"] = round(published / max(duration * rate, 1e-9), 1)
    return {**out, "graph_ready_s": ready, "cpu_probe_ms_before_after": probe}


def samples_at_period(play, period: float = 0.005) -> int:
    """How many samples the segmenter encodes of a playback once it is brought to the task's
    ``period`` (:mod:`rcbht_monitor.taxonomy.resample`, bins broken at each state as the
    segmenter breaks them: :meth:`~rcbht_monitor.taxonomy.resample.Resampler.break_bin`)."""
    from rcbht_monitor.taxonomy.resample import Resampler

    rs, n = Resampler(int(round(period * 1e9))), 0
    for k, names in play.events():
        if names:
            n += len(rs.break_bin())
        n += len(rs.push(round(float(play.t[k]) * 1e9), play.wrench[k]))
    return n + len(rs.flush())


def _report(got, ends, expected, counts, rate, n_trials, cpu, wall, memory, died) -> dict:
    published, encodable = counts
    encoded = sum(e["n_samples"] for e in ends)
    lost = [f for e in ends for f in e["flags"] if f.startswith("samples-lost")]
    verdicts = [v for v in got if v["checkpoint"] != "alarm"]
    # a verdict closed by the next state's message, apart from the trial's last two (last
    # state and end), which wait `end_hold` for stragglers after the end message
    runs: list[list[int]] = []  # the verdicts of each trial run (back to back, in order)
    for k, v in enumerate(verdicts):
        if not runs or verdicts[runs[-1][-1]]["trial"] != v["trial"]:
            runs.append([])
        runs[-1].append(k)
    tail = {k for ks in runs for k in ks[-2:]}
    lat = [v["latency_ms"] for k, v in enumerate(verdicts) if "latency_ms" in v and k not in tail]
    end_lat = [verdicts[k]["latency_ms"] for k in tail if "latency_ms" in verdicts[k]]
    alarm_lat = [v["latency_ms"] for v in got if v["checkpoint"] == "alarm" and "latency_ms" in v]
    stages = _stages([v for k, v in enumerate(verdicts) if k not in tail])
    alarm_stages = _stages([v for v in got if v["checkpoint"] == "alarm"])
    return {"rate": rate, "sample_rate_hz": 200 * rate, "trials": n_trials,
            "verdicts": len(verdicts), "expected_verdicts": expected,
            "alarms": len(got) - len(verdicts), "samples_published": published,
            "samples_at_period": encodable, "samples_encoded": encoded,
            "lost_samples": encodable - encoded, "loss_flags": lost,
            "latency_ms": {"n": len(lat), "p50": _pct(lat, 50), "p99": _pct(lat, 99),
                           "max": round(max(lat), 2) if lat else None},
            "latency_stages_ms": stages,
            "end_latency_ms": {"n": len(end_lat), "p50": _pct(end_lat, 50),
                               "p99": _pct(end_lat, 99)},
            "alarm_latency_ms": {"n": len(alarm_lat), "p50": _pct(alarm_lat, 50),
                                 "p99": _pct(alarm_lat, 99)},
            "alarm_latency_stages_ms": alarm_stages,
            "cpu_percent_of_a_core": cpu, "wall_s": round(wall, 1),
            "memory_mib": memory, "node_died": died, "got": got}


def _stages(rows: Sequence[dict]) -> dict[str, dict]:
    """p50 / p99 of each latency stage (``stages_ms`` of the verdicts)."""
    from rcbht_monitor.online.messages import STAGES

    per = {name: [v["stages_ms"][name] for v in rows if "stages_ms" in v] for name in STAGES}
    return {name: {"p50": _pct(x, 50), "p99": _pct(x, 99)} for name, x in per.items()}


def split(rows: Sequence[dict]) -> tuple[list[dict], list[dict]]:
    """(verdicts, alarms) in the ``rcbht predict`` schema, each in arrival order: an alarm and
    the verdict next to it come on two topics, so their relative order over DDS is not fixed."""
    return ([{k: v[k] for k in KEYS} for v in rows if v["checkpoint"] != "alarm"],
            [{k: v[k] for k in (*KEYS, "t")} for v in rows if v["checkpoint"] == "alarm"])


def differences(got: tuple, want: tuple, most: int = 10) -> list[dict]:
    """The first verdicts and alarms (of :func:`split`) that differ from `rcbht predict`, or
    are missing."""
    out = []
    for kind, g, w in zip(("verdict", "alarm"), got, want):
        for k in range(max(len(g), len(w))):
            a, b = (g[k] if k < len(g) else None), (w[k] if k < len(w) else None)
            if a != b:
                out.append({"kind": kind, "index": k, "got": a, "predict": b})
    return out[:most]


def compare(got: list[dict], want: list[dict]) -> dict:
    """Whether the verdicts and alarms that arrived equal `rcbht predict`'s; if not, the
    first differences and every one judged on incomplete data, with its flags."""
    if split(got) == split(want):
        return {"verdicts_equal_predict": True}
    return {"verdicts_equal_predict": False, "differences": differences(split(got), split(want)),
            "incomplete": [f"{v['trial']} {v['checkpoint']}: {'; '.join(v['flags'])}"
                           for v in got if not v["complete"]]}


def add_layout_arguments(ap) -> None:
    """``--realtime``, ``--together`` and ``--separate`` for the benchmark scripts (see
    :func:`layout`); the default layout is the launch files' (``nodes.demo.TOGETHER``)."""
    from rcbht_monitor.nodes.demo import TOGETHER

    ap.add_argument("--realtime", type=int, default=0, metavar="PRIORITY",
                    help="SCHED_FIFO priority (1-99) for the segmenter, composer and monitor "
                         "(the state path; needs CAP_SYS_NICE or an rtprio limit)")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--together", nargs="+", default=list(TOGETHER), metavar="NODE",
                       help="host these nodes in one rcbht_container process (default: the "
                            f"launch files' layout, {' '.join(TOGETHER)})")
    group.add_argument("--separate", dest="together", action="store_const", const=[],
                       help="every node a process of its own")


def layout(args) -> dict:
    """The :func:`run_graph` keywords for ``--realtime`` and ``--together``."""
    rt = [f"realtime_priority:={args.realtime}"] if args.realtime else []
    return {"per_node": {n: rt for n in STATE_PATH}, "together": args.together}
