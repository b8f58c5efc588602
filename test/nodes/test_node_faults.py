"""Node faults over DDS: bad bundles, the short soak script, nodes killed and restarted
mid-trial."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rcbht_monitor.io.trials import load_trial
from rcbht_monitor.learn.bundle import load_bundle
from rcbht_monitor.nodes.processes import stop_processes

from conftest import ROOT
from helpers.chain import BIN, KEYS, REAL_LONG, SIM_S, Chain, deliver, offline, publish


def _bad_bundle(tmp_path: Path, kind: str) -> Path:
    import zipfile

    src = load_bundle().path
    out = tmp_path / f"{kind}.npz"
    raw = Path(src).read_bytes()
    if kind == "truncated":
        out.write_bytes(raw[: len(raw) // 2])
    else:  # a valid bundle of other taxonomy constants
        with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w") as zout:
            for info in zin.infolist():
                data = zin.read(info)
                if info.filename == "meta.json":
                    meta = json.loads(data)
                    meta["taxonomy_sha256"] = "0" * 64
                    data = json.dumps(meta).encode()
                zout.writestr(info, data)
    return out




def _spawn(script: str, *ros_args: str, domain: int) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    return subprocess.Popen([str(BIN / script), "--ros-args", *ros_args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.mark.ros
def test_soak_script_short_variant(ros, data_dir, tmp_path):
    """The CI variant of benchmarks/soak.py (the hour-long soak through the node graph as
    processes, in the launch files' layout): 8 trials twice at 1 kHz; nothing lost, every
    verdict and alarm as predicted, the memory series reported."""
    out = tmp_path / "soak.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "soak.py"), str(data_dir),
                           "--trials", "8", "--repeat", "2", "--memory-every", "5",
                           "--domain", str(ros.domain_id), "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    report = json.loads(out.read_text())
    assert proc.returncode == 0, (proc.stdout[-2000:], proc.stderr[-2000:])
    assert report["lost_samples"] == 0 and report["samples_published"] > 0
    assert report["verdicts"] == report["expected_verdicts"] > 0
    assert report["verdicts_equal_predict"] and report["node_died"] is None
    assert report["graph_ready_s"] is not None  # every node listened before the first sample
    target = report["latency_target"]  # reported against 5 ms; met or not depends on the host
    assert target["p99_ms"] == 5.0 and target["measured_p99_ms"] == report["latency_ms"]["p99"]
    mem = report["memory_summary_mib"]
    # the launch files' layout: the state path in one process, the anytime composer apart
    assert set(mem) == {"primitive_segmenter+behavior_composer+failure_monitor",
                        "anytime_composer"}
    assert all(m["warm"] > 0 and m["end"] > 0 for m in mem.values())


@pytest.mark.ros
@pytest.mark.parametrize("kind, message", [
    ("truncated", "truncated or corrupt"),
    ("taxonomy", "was trained with other taxonomy constants"),
])
def test_failure_monitor_refuses_bad_bundle(ros, tmp_path, kind, message):
    bad = _bad_bundle(tmp_path, kind)
    if kind == "taxonomy":  # only the fingerprint differs: the taxonomy check refuses it
        from rcbht_monitor.learn.bundle import ModelBundleError

        with pytest.raises(ModelBundleError, match="retrain it"):
            load_bundle(bad)
    proc = _spawn("failure_monitor", "-p", f"model:={bad}", domain=ros.domain_id)
    try:
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode not in (0, None)
    assert message in out and str(bad) in out, out[-2000:]


def _listen(ros):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus

    from rcbht_monitor.nodes.qos import latched
    from rcbht_monitor.nodes.topics import TOPICS
    from rcbht_monitor.nodes.verdicts import parse_status

    got: list[dict] = []

    def on_status(stm) -> None:
        d = parse_status(stm)
        values = {kv.key: kv.value for kv in stm.values}
        d.update(level=stm.level, flags=values.get("flags", ""), model=values.get("model", ""))
        got.append(d)

    node = rclpy.create_node("fault_listener", context=ros.context)
    node.create_subscription(DiagnosticStatus, TOPICS["verdict"], on_status, latched(10))
    ros.add(node)
    return node, got


def _graph_ready(node) -> bool:
    return all([node.get_subscriptions_info_by_topic("/wrench"),
                node.get_subscriptions_info_by_topic("/rcbht/primitives"),
                node.get_publishers_info_by_topic("/rcbht/state_summary"),
                node.get_subscriptions_info_by_topic("/rcbht/state_summary"),
                node.get_publishers_info_by_topic("/rcbht/verdict")])


def _kill_and_restart(ros, bundle, data_dir, victim: str):
    """Segmenter, composer and monitor as processes; a player with a long and a short trial
    (rate 5); SIGKILL ``victim`` after the long trial's insertion verdict and restart it.
    Returns (verdicts before the kill, verdicts after, long trial, short trial)."""
    long_trial, short = load_trial(data_dir / REAL_LONG), load_trial(data_dir / SIM_S)
    node, got = _listen(ros)
    args = {"primitive_segmenter": ("-p", "wrench_qos:=reliable")}  # no drops on a busy host
    scripts = ("primitive_segmenter", "behavior_composer", "failure_monitor")
    procs = {s: _spawn(s, *args.get(s, ()), domain=ros.domain_id) for s in scripts}
    extra: list[subprocess.Popen] = []
    try:
        assert ros.spin_until(lambda: _graph_ready(node), timeout=40), "graph did not start"
        extra.append(_spawn("wrench_player", "-p", f"trial:={long_trial.path}{os.pathsep}"
                            f"{short.path}", "-p", "rate:=5.0", "-p", "start_delay:=0.5",
                            domain=ros.domain_id))
        assert ros.spin_until(lambda: any(v["checkpoint"] == "insertion" for v in got),
                              timeout=40), got
        before = len(got)
        procs[victim].kill()  # SIGKILL: no clean shutdown, nothing flushed
        procs[victim].wait(timeout=5)
        extra.append(procs[victim])
        procs[victim] = _spawn(victim, *args.get(victim, ()), domain=ros.domain_id)
        assert ros.spin_until(lambda: any(v["trial"] == short.id and v["checkpoint"] == "end"
                                          for v in got), timeout=60), got
        ros.spin_until(lambda: False, timeout=0.5)
    finally:
        stop_processes([*procs.values(), *extra], drain=True)
    return got[:before], got[before:], long_trial, short


def _check_restart(bundle, first, after, long_trial, short, flag):
    from diagnostic_msgs.msg import DiagnosticStatus

    want_long = {w[0]: w for w in offline(bundle, long_trial)}
    assert [v["checkpoint"] for v in first] == ["approach", "rotation", "insertion"]
    assert all(v["complete"] and tuple(v[k] for k in KEYS) == want_long[v["checkpoint"]]
               for v in first)
    affected = [v for v in after if v["trial"] != short.id]
    for v in affected:  # the killed trial: WARN and incomplete, or nothing at all
        assert not v["complete"] and v["level"] == DiagnosticStatus.WARN, affected
        assert flag in v["flags"], v
    seen = [(v["trial"], v["checkpoint"]) for v in first + after]
    assert len(seen) == len(set(seen)), seen
    nxt = [v for v in after if v["trial"] == short.id]
    assert [tuple(v[k] for k in KEYS) for v in nxt] == offline(bundle, short), \
        [(v["checkpoint"], v["p_failure"], v["complete"], v["flags"]) for v in nxt]
    assert all(v["complete"] and v["level"] in (DiagnosticStatus.OK, DiagnosticStatus.ERROR)
               for v in nxt)
    assert all(f"sha256:{bundle.file_sha256}" in v["model"] for v in first + after)


@pytest.mark.ros
def test_composer_killed_mid_trial(ros, data_dir, bundle):
    """SIGKILL the behavior_composer mid-trial and restart it: the rest of that trial is
    WARN/incomplete ('primitives-missing'), the next trial is exact; every verdict carries
    the bundle's SHA-256."""
    first, after, long_trial, short = _kill_and_restart(ros, bundle, data_dir,
                                                        "behavior_composer")
    _check_restart(bundle, first, after, long_trial, short, "primitives-missing")


@pytest.mark.ros
def test_segmenter_killed_mid_trial(ros, data_dir, bundle):
    first, after, long_trial, short = _kill_and_restart(ros, bundle, data_dir,
                                                        "primitive_segmenter")
    _check_restart(bundle, first, after, long_trial, short, "joined-mid-trial")


@pytest.mark.ros
def test_player_killed_and_restarted_mid_trial(ros, data_dir, bundle):
    """SIGKILL the wrench_player in the long trial's Mating and start a new player with the
    short trial: the interrupted trial's last verdicts are WARN ('interrupted', by the
    timeout or the next trial's name), never confident; the next trial is exact."""
    from diagnostic_msgs.msg import DiagnosticStatus

    long_trial, short = load_trial(data_dir / REAL_LONG), load_trial(data_dir / SIM_S)
    node, got = _listen(ros)
    scripts = ("primitive_segmenter", "behavior_composer", "failure_monitor")
    args = {"primitive_segmenter": ("-p", "wrench_qos:=reliable")}
    procs = [_spawn(s, *args.get(s, ()), domain=ros.domain_id) for s in scripts]
    try:
        assert ros.spin_until(lambda: _graph_ready(node), timeout=40), "graph did not start"
        player = _spawn("wrench_player", "-p", f"trial:={long_trial.path}", "-p", "rate:=5.0",
                        "-p", "start_delay:=0.5", domain=ros.domain_id)
        procs.append(player)
        assert ros.spin_until(lambda: any(v["checkpoint"] == "insertion" for v in got),
                              timeout=40), got
        player.kill()
        player.wait(timeout=5)
        procs.append(_spawn("wrench_player", "-p", f"trial:={short.path}", "-p", "rate:=5.0",
                            "-p", "start_delay:=0.5", domain=ros.domain_id))
        assert ros.spin_until(lambda: any(v["trial"] == short.id and v["checkpoint"] == "end"
                                          for v in got), timeout=60), got
    finally:
        stop_processes(procs, drain=True)
    want_long = {w[0]: w for w in offline(bundle, long_trial)}
    first = [v for v in got if v["trial"] == long_trial.id]
    assert [v["checkpoint"] for v in first][:3] == ["approach", "rotation", "insertion"]
    assert all(v["complete"] and tuple(v[k] for k in KEYS) == want_long[v["checkpoint"]]
               for v in first[:3])
    cut = first[3:]
    assert [v["checkpoint"] for v in cut] == ["mating", "end"], cut
    for v in cut:
        assert not v["complete"] and v["level"] == DiagnosticStatus.WARN, v
        assert "interrupted:" in v["flags"], v
    nxt = [v for v in got if v["trial"] == short.id]
    assert [tuple(v[k] for k in KEYS) for v in nxt] == offline(bundle, short)
    assert all(v["complete"] for v in nxt)


@pytest.mark.ros
@pytest.mark.parametrize("order", ["name-first", "history-first", "samples-first"])
def test_segmenter_restart_order(ros, data_dir, bundle, order):
    """The restarted segmenter's callbacks driven in-process in the orders DDS can deliver
    them: latched trial name and state (history) versus the first live samples. Samples that
    come first wait (``startup_hold``) for the history, so the fragment is always flagged."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from rcbht_monitor.nodes.primitive_segmenter import PrimitiveSegmenter

    trial = load_trial(data_dir / REAL_LONG)
    k0 = int(np.searchsorted(trial.t, 12.0))  # in Mating
    chain = Chain(bundle)  # the first segmenter (a core), the composer and the monitor
    events = publish(trial)
    deliver(chain, events[:next(i for i, ev in enumerate(events)
                                if ev[0] == "wrench" and ev[4] == k0 + 1)])
    assert [v["checkpoint"] for v in chain.verdicts] == ["approach", "rotation", "insertion"]
    before = len(chain.verdicts)
    node = ros.add(PrimitiveSegmenter(context=ros.context))  # the segmenter restarted
    node.send = chain.route  # the composer and the monitor survived
    t0 = node.started_ns

    def sample(k: int) -> None:
        msg = WrenchStamped()
        ns = 10**18 + round(float(trial.t[k]) * 1e9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
        f, m = msg.wrench.force, msg.wrench.torque
        f.x, f.y, f.z, m.x, m.y, m.z = (float(v) for v in trial.wrench[k])
        node.on_wrench(serialize_message(msg), {"source_timestamp": t0 + 1000 + k,
                                                "publication_sequence_number": k + 1})

    def name() -> None:
        node.on_trial(String(data=trial.id), {"source_timestamp": t0 - 10**10})

    def history() -> None:
        node.on_state(String(data="mating"), {"source_timestamp": t0 - 5 * 10**9})
        node.on_tick()

    early = {"name-first": 10, "history-first": 0, "samples-first": 50}[order]
    try:
        if order != "samples-first":
            name()
        if order == "history-first":
            history()
        for k in range(k0, k0 + early):
            sample(k)
        if order == "samples-first":
            name()
        if order != "history-first":
            history()
        for k in range(k0 + early, k0 + 1000):
            sample(k)
        node.on_state(String(data="end"), {})
    finally:
        node.send = lambda msgs: None  # the fixture's close() must not route again
    after = chain.verdicts[before:]
    assert [v["checkpoint"] for v in after] == ["mating", "end"], after  # in the right state
    assert all(not v["complete"] and "joined-mid-trial" in v["flags"] for v in after), \
        [(v["trial"], v["checkpoint"], v["verdict"], v["complete"]) for v in after]


@pytest.mark.ros
def test_incompatible_qos_on_an_input_is_an_error_on_diagnostics(ros):
    """A best-effort publisher against a reliable subscription (controller_state; the wrench
    with ``wrench_qos: reliable``, a subscription of the segmenter's unspun input node;
    the monitor's state summaries): an ERROR status ``rcbht: qos`` on /diagnostics naming
    the topic and the policy, once per topic."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import WrenchStamped
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from rcbht_monitor.nodes.failure_monitor import FailureMonitor
    from rcbht_monitor.nodes.primitive_segmenter import PrimitiveSegmenter

    got: list[tuple[str, str, int]] = []
    listener = ros.add(rclpy_node(ros, "qos_listener"))
    listener.create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda arr: got.extend(({kv.key: kv.value for kv in s.values}["topic"],
                                {kv.key: kv.value for kv in s.values}["policy"], s.level)
                               for s in arr.status if s.name == "rcbht: qos"), 100)
    ros.add(PrimitiveSegmenter(context=ros.context, parameter_overrides=[
        Parameter("wrench_qos", value="reliable")]))
    ros.add(FailureMonitor(context=ros.context))
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    for msg_type, topic in ((String, "controller_state"), (WrenchStamped, "wrench"),
                            (String, "rcbht/state_summary")):
        listener.create_publisher(msg_type, topic, best_effort)
    want = {("controller_state", "RELIABILITY"), ("wrench", "RELIABILITY"),
            ("rcbht/state_summary", "RELIABILITY")}
    assert ros.spin_until(lambda: want <= {(t, p) for t, p, _ in got}, timeout=20), got
    ros.spin_until(lambda: False, timeout=0.5)
    assert all(level == DiagnosticStatus.ERROR for *_, level in got)
    assert len(got) == len({(t, p) for t, p, _ in got}), got  # once per topic and policy


def rclpy_node(ros, name: str):
    import rclpy

    return rclpy.create_node(name, context=ros.context)


@pytest.mark.ros
def test_monitor_killed_mid_trial_marks_what_it_issues_again(ros, data_dir, bundle):
    """SIGKILL the failure_monitor mid-trial and restart it: it judges the latched state
    summaries again, and every verdict it had published before is flagged `reissued`; no
    verdict is issued twice unmarked; the next trial is exact."""
    first, after, long_trial, short = _kill_and_restart(ros, bundle, data_dir, "failure_monitor")
    before = {(v["trial"], v["checkpoint"]) for v in first}
    assert any("reissued" in v["flags"] for v in after)  # the latched summaries came again
    for v in after:
        if (v["trial"], v["checkpoint"]) in before:
            assert "reissued" in v["flags"], v
    fresh = [(v["trial"], v["checkpoint"]) for v in first + after if "reissued" not in v["flags"]]
    assert len(fresh) == len(set(fresh)), fresh
    nxt = [v for v in after if v["trial"] == short.id]
    assert [tuple(v[k] for k in KEYS) for v in nxt] == offline(bundle, short)
    assert all("reissued" not in v["flags"] for v in nxt)
