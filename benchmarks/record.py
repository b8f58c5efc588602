"""The trial recorder at a real sensor rate: press_fit_demo trials published back to back
(wrench at 1 kHz, best effort as a sensor driver publishes; states latched; each trial's end
state after its last sample) for DURATION seconds, recorded by trial_recorder in a process of
its own, then every bag read back with an independent reader (mcap + mcap-ros2-support) and
compared with what was published, message for message: header stamps, values, states.

Prints published vs recorded counts, one line per trial (its bag, samples, states, check),
the recorder's CPU, and exits 1 on any loss or difference.

    .venv/bin/python benchmarks/record.py --duration 600        # make record-check
    .venv/bin/python benchmarks/record.py --duration 20 --rate 1000 --out /tmp/rec --keep
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the repository: benchmarks.*, rcbht_monitor

from benchmarks.ros_graph import cpu_seconds  # noqa: E402
from rcbht_monitor.nodes.processes import stop_processes  # noqa: E402

TASK = ROOT / "config" / "tasks" / "press_fit_demo.yaml"


@dataclass
class Published:
    """One trial as published: the header stamps (ns) and values of its samples, and its
    state messages in order (the end state last)."""

    stamps: list[int] = field(default_factory=list)
    values: list[tuple[float, ...]] = field(default_factory=list)
    states: list[str] = field(default_factory=list)


def spawn_recorder(out: Path, domain: int, task: Path = TASK, *params: str
                   ) -> subprocess.Popen:
    """trial_recorder as a process (this checkout's code) on ``domain``."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONPATH=str(ROOT))
    args = [f"output:={out}", f"task:={task}", *params]
    return subprocess.Popen([sys.executable, "-m", "rcbht_monitor.nodes.trial_recorder",
                             "--ros-args", *[x for a in args for x in ("-p", a)]],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


class Publisher:
    """Publishes trials of the task at their sensor rate from a thread of its own, keeping
    what it published (:class:`Published` per trial)."""

    def __init__(self, context, task: Path = TASK, gap: float = 0.3) -> None:
        import rclpy
        from geometry_msgs.msg import WrenchStamped
        from rclpy.qos import qos_profile_sensor_data
        from std_msgs.msg import String

        from rcbht_monitor.nodes.qos import latched
        from rcbht_monitor.taxonomy.task import load_task

        self.task = load_task(task)
        self.node = rclpy.create_node("record_bench_publisher", context=context)
        self.pub_w = self.node.create_publisher(WrenchStamped, self.task.topics["wrench"],
                                                qos_profile_sensor_data)
        self.pub_s = self.node.create_publisher(String, self.task.topics["state"], latched(10))
        self.msg_types = WrenchStamped, String
        self.gap = gap
        self.trials: list[Published] = []
        self.stop = threading.Event()
        self.thread: threading.Thread | None = None

    def wait_for_recorder(self, timeout: float = 30.0) -> bool:
        """True once the recorder subscribes the wrench and (twice) the state topic."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.pub_w.get_subscription_count() >= 1 and \
                    self.pub_s.get_subscription_count() >= 2:
                return True
            time.sleep(0.05)
        return False

    def start(self, duration: float, rate: float = 1000.0) -> None:
        self.thread = threading.Thread(target=self._run, args=(duration, rate), daemon=True)
        self.thread.start()

    def _run(self, duration: float, rate: float) -> None:
        from rcbht_monitor.io.playback import playback_of
        from rcbht_monitor.io.synthetic import press_fit_trial

        plays = [playback_of(press_fit_trial(kind, seed=k, rate=rate))
                 for k, kind in enumerate(("success", "failure", "success", "failure"))]
        end = time.monotonic() + duration
        k = 0
        while time.monotonic() < end and not self.stop.is_set():
            self._play(plays[k % len(plays)], end)
            k += 1
            time.sleep(self.gap)

    def _play(self, rp, end: float) -> None:
        """One trial, paced by its sample times (cut at ``end``: its end state still sent)."""
        W, S = self.msg_types
        pub = Published()
        self.trials.append(pub)
        msg = W()
        msg.header.frame_id = "ft_sensor"
        t0, start = float(rp.t[0]), time.monotonic()
        base = time.time_ns()
        for k in range(len(rp.t)):
            due = start + (float(rp.t[k]) - t0)
            if due >= end or self.stop.is_set():
                break
            while (left := due - time.monotonic()) > 0:
                time.sleep(min(left, 0.002))
            for name in rp.state_at.get(k, ()):
                self.pub_s.publish(S(data=name))
                pub.states.append(name)
            ns = base + round((float(rp.t[k]) - t0) * 1e9)
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            f, m = msg.wrench.force, msg.wrench.torque
            values = tuple(float(v) for v in rp.wrench[k])
            f.x, f.y, f.z, m.x, m.y, m.z = values
            self.pub_w.publish(msg)
            pub.stamps.append(ns)
            pub.values.append(values)
        if not self.stop.is_set():
            self.pub_s.publish(S(data=self.task.end_states[0]))
            pub.states.append(self.task.end_states[0])

    def join(self) -> None:
        if self.thread is not None:
            self.thread.join()

    def close(self) -> None:
        self.stop.set()
        self.join()
        self.node.destroy_node()


def read_bag(bag: Path) -> Published:
    """A bag's samples and states, read with mcap + mcap-ros2-support (not rosbags)."""
    from mcap_ros2.reader import read_ros2_messages

    got = Published()
    (file,) = bag.glob("*.mcap")
    for m in read_ros2_messages(str(file)):
        if m.schema.name == "std_msgs/msg/String":
            got.states.append(m.ros_msg.data)
            continue
        st, f, t = m.ros_msg.header.stamp, m.ros_msg.wrench.force, m.ros_msg.wrench.torque
        got.stamps.append(st.sec * 1_000_000_000 + st.nanosec)
        got.values.append((f.x, f.y, f.z, t.x, t.y, t.z))
    return got


@dataclass
class Check:
    """Published vs recorded: totals, one line per trial, the differences found."""

    published: int
    recorded: int
    lines: list[str]
    problems: list[str]

    @property
    def ok(self) -> bool:
        return not self.problems and self.published == self.recorded


def check(published: list[Published], out: Path) -> Check:
    """Each published trial against the bag holding its first sample, message for message
    (a trial cut short at the end of the run is compared as far as it was published)."""
    import csv

    with (out / "LABELS.csv").open(newline="") as fh:
        rows = {r["trial"]: r for r in csv.DictReader(fh)}
    bags = {b.name: read_bag(out / b.name) for b in sorted(out.iterdir()) if b.is_dir()}
    by_first = {g.stamps[0]: (name, g) for name, g in bags.items() if g.stamps}
    lines, problems = [], []
    recorded = sum(len(g.stamps) for g in bags.values())
    for i, pub in enumerate(p for p in published if p.stamps):
        name, got = by_first.get(pub.stamps[0], ("-", Published()))
        same = (got.stamps == pub.stamps and got.values == pub.values
                and got.states == pub.states)
        note = rows.get(name, {}).get("note", "no LABELS.csv row")
        lines.append(f"trial {i + 1:>3}  {name:<30} samples {len(got.stamps):>6}/"
                     f"{len(pub.stamps):<6} states {len(got.states)}/{len(pub.states)}  "
                     f"{'ok' if same else 'DIFFERS'}{f'  ({note})' if note else ''}")
        if not same:
            problems.append(f"trial {i + 1} ({name}): the bag differs from what was published")
        if name not in rows:
            problems.append(f"trial {i + 1} ({name}): no LABELS.csv row")
    extra = set(bags) - {by_first.get(p.stamps[0], ("-",))[0] for p in published if p.stamps}
    if extra:
        problems.append(f"bags of no published trial: {sorted(extra)}")
    return Check(sum(len(p.stamps) for p in published), recorded, lines, problems)


def run(duration: float, out: Path, domain: int, rate: float = 1000.0,
        report=print) -> Check:
    """Record ``duration`` s of trials at ``rate`` Hz into ``out`` and check the bags."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    proc = spawn_recorder(out, domain)
    pub = Publisher(ctx)
    try:
        if not pub.wait_for_recorder():
            raise RuntimeError("trial_recorder did not subscribe within 30 s")
        time.sleep(1.0)  # let the recorder's wrench reader match the publisher too
        cpu0, t0 = cpu_seconds(proc.pid), time.monotonic()
        pub.start(duration, rate)
        pub.join()
        time.sleep(1.0)  # the last end state recorded after the reorder window
        cpu = (cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - t0)
    finally:
        pub.close()
        stop_processes([proc], drain=True)
        rclpy.shutdown(context=ctx)
    result = check(pub.trials, out)
    report(f"published {result.published} samples in {len(pub.trials)} trials over "
           f"{duration:g} s at {rate:g} Hz; recorded {result.recorded} "
           f"(lost {result.published - result.recorded}); recorder CPU {100 * cpu:.0f} % "
           "of a core")
    for line in result.lines:
        report(line)
    for p in result.problems:
        report(f"PROBLEM: {p}")
    report("OK: every published sample and state is in the bags, as published" if result.ok
           else "FAILED")
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=600.0, help="s of trials (default 600)")
    ap.add_argument("--rate", type=float, default=1000.0, help="sensor rate, Hz (default 1000)")
    ap.add_argument("--out", type=Path, help="folder to record into (default: a temporary one)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    ap.add_argument("--domain", type=int, default=215, help="ROS domain (tests use 110-209)")
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    tmp = None if args.out else Path(tempfile.mkdtemp(prefix="rcbht-record-"))
    out = args.out or tmp / "trials"
    try:
        ok = run(args.duration, out, args.domain, args.rate).ok
    finally:
        if tmp is not None and not args.keep:
            shutil.rmtree(tmp)
        elif tmp is not None:
            print(f"kept {out}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
