"""The node graph over real DDS: verdicts equal `rcbht predict`; console scripts, bags,
parameters from YAML, remapping, clean exit on SIGINT/SIGTERM."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed (pip install .[ros])")

from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from std_msgs.msg import Bool  # noqa: E402

from benchmarks.ros_graph import split  # noqa: E402
from rcbht_monitor.io.loading import convert  # noqa: E402
from rcbht_monitor.io.trials import find_trials, load_trial  # noqa: E402
from rcbht_monitor.nodes.all_in_one import build  # noqa: E402
from rcbht_monitor.nodes.paths import bindir  # noqa: E402
from rcbht_monitor.nodes.processes import ready_counts, wait_for_graph  # noqa: E402
from rcbht_monitor.nodes.qos import latched  # noqa: E402
from rcbht_monitor.nodes.topics import TOPICS  # noqa: E402
from rcbht_monitor.nodes.verdicts import parse_status  # noqa: E402

from conftest import ROOT, next_domain  # noqa: E402

BIN = bindir()  # beside the interpreter (pip) or in a colcon install space
# the fewest subscribers per topic once every node of the graph listens (the nodes' own, as
# rcbht_monitor.nodes.demo waits for them)
GRAPH_READY = {"trial": 1, "wrench": 1, "state": 3, "primitives": 2, "summary": 1, "prefix": 1}
KEYS = ("trial", "checkpoint", "verdict", "p_failure", "failure_class")


def listen(ros, name="listener"):
    import rclpy

    got, alarms = [], []
    node = rclpy.create_node(name, context=ros.context)
    node.create_subscription(DiagnosticStatus, TOPICS["verdict"],
                             lambda st: got.append(parse_status(st)), latched(10))
    node.create_subscription(Bool, TOPICS["alarm"], lambda b: alarms.append(b.data), latched(1))
    ros.add(node)
    return got, alarms


def expected(bundle, folders):
    """`rcbht predict` for the folders: verdicts and anytime alarms, in its order."""
    return [v for f in folders for v in bundle.predict_trial(load_trial(f))]


def pick(data_dir, per_dataset):
    out = []
    for ds, n in per_dataset.items():
        found, _ = find_trials(data_dir / ds)
        out += found[:: max(1, len(found) // n)][:n]
    return out


def test_graph_verdicts_equal_predict(ros, data_dir, bundle):
    folders = pick(data_dir, {"SIM_HIRO_ONE_SA_SUCCESS": 3, "SIM_HIRO_ONE_SA_ERROR_CHARAC": 5,
                              "REAL_HIRO_ONE_SA_ERROR_CHARAC": 3, "REAL_HIRO_ONE_SA_SUCCESS": 1})
    want = expected(bundle, folders)
    got, alarms = listen(ros)
    nodes = build(ros.context, {"wrench_player": {
        "trial": os.pathsep.join(map(str, folders)), "rate": 4.0, "start_delay": 0.5}})
    ros.add(*nodes)
    assert ros.spin_until(lambda: len(got) >= len(want), timeout=120), (len(got), len(want))
    assert split(got) == split(want)
    # the monitor took every state summary from the composer beside it, not from the topic
    monitor = next(n for n in nodes if n.get_name() == "failure_monitor")
    assert monitor.handed == sum(v["checkpoint"] != "alarm" for v in want)
    # and both composers every segmenter message from the segmenter, none from the topic
    for name in ("behavior_composer", "anytime_composer"):
        composer = next(n for n in nodes if n.get_name() == name)
        assert composer.handed > len(folders) * 10, (name, composer.handed)
        assert not [s for s in composer.subscriptions if s.topic_name.endswith("primitives")]
    assert split(want)[1], "no anytime alarm among these trials: nothing compared"
    assert all(v["complete"] for v in got)
    timed = [v for v in got if "latency_ms" in v]  # where the latency went, over DDS too
    assert timed and all(sum(v["stages_ms"].values()) == pytest.approx(v["latency_ms"], abs=0.01)
                         for v in timed)
    # state verdicts count from the state message's publication (its DDS source timestamp)
    assert all(v["stages_ms"]["to_segmenter"] > 0 for v in timed if v["checkpoint"] != "alarm")
    last = [v for v in want if v["trial"] == want[-1]["trial"]]
    # latched by a confident failure or the anytime alarm (an uncertain outcome never)
    assert alarms and alarms[-1] == any(v["outcome"] == "failure" for v in last)


def test_uncertain_verdicts_warn_over_dds_and_never_latch(ros, data_dir, bundle, tmp_path):
    """A bundle never confident of a failure (threshold 1): a failure trial's verdicts
    arrive as WARN, outcome uncertain with its reason, complete; the alarm stays down."""
    import rclpy

    from rcbht_monitor.learn.bundle import load_bundle

    from helpers.decisions import with_thresholds

    path = tmp_path / "never_confident.npz"
    with_thresholds(bundle, fail=1.0).save(path)
    folder = data_dir / "SIM_HIRO_ONE_SA_ERROR_CHARAC" / "XX+x0.0074"
    want = expected(load_bundle(path), [folder])
    got, alarms = listen(ros)
    raw = []
    probe = ros.add(rclpy.create_node("levels", context=ros.context))
    probe.create_subscription(DiagnosticStatus, TOPICS["verdict"], raw.append, latched(10))
    ros.add(*build(ros.context, {"wrench_player": {"trial": str(folder), "rate": 4.0,
                                                   "start_delay": 0.5},
                                 "failure_monitor": {"model": str(path)}}))
    assert ros.spin_until(lambda: len(got) >= len(want) and len(raw) >= len(want), timeout=60)
    assert split(got) == split(want)
    uncertain = [(st, v) for st, v in zip(raw, got) if v["outcome"] == "uncertain"]
    assert uncertain, [v["outcome"] for v in got]
    for st, v in uncertain:
        values = {kv.key: kv.value for kv in st.values}
        assert st.level == DiagnosticStatus.WARN and st.message.startswith("uncertain (")
        assert values["uncertain_reason"] == v["uncertain_reason"] == "weak-evidence"
        assert float(values["novelty"]) >= 0 and values["complete"] == "true"
    ros.spin_until(lambda: False, timeout=0.5)  # a latch would have arrived by now
    assert alarms and not any(alarms)


def test_bag_replay_equals_folder(ros, data_dir, bundle, tmp_path):
    folder = data_dir / "SIM_HIRO_ONE_SA_SUCCESS" / "20160911-2207-SideApproach-S"
    bag = convert(folder, tmp_path / "trial_bag")
    want = expected(bundle, [folder])
    got, _ = listen(ros)
    ros.add(*build(ros.context, {"wrench_player": {"trial": str(bag), "rate": 4.0,
                                                   "start_delay": 0.5}}))
    assert ros.spin_until(lambda: len(got) >= len(want), timeout=60)
    assert split(got) == split(want)


def _spawn(script, *ros_args, domain):
    return _spawn_args((script,), *ros_args, domain=domain)


def _spawn_args(command, *ros_args, domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    return subprocess.Popen([str(BIN / command[0]), *command[1:], "--ros-args", *ros_args],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_container_refuses_unknown_nodes():
    for names in ([], ["failure_monitor", "failure_monitor"], ["no_such_node"]):
        proc = subprocess.run([str(BIN / "rcbht_container"), *names], capture_output=True,
                              text=True, timeout=30)
        assert proc.returncode == 2 and "usage: rcbht_container" in proc.stderr, names


def _stop(proc, sig=signal.SIGINT):
    t0 = time.monotonic()
    proc.send_signal(sig)
    try:
        proc.communicate(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    return proc.returncode, time.monotonic() - t0


def _outputs(procs, names) -> str:
    """What each process printed (stopped first), for a failure message."""
    out = []
    for name, p in zip(names, procs):
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
        try:
            text = p.communicate(timeout=5)[0]
        except subprocess.TimeoutExpired:
            p.kill()
            text = p.communicate()[0]
        out.append(f"--- {name} (exit {p.returncode}):\n{text[-1500:]}")
    return "\n".join(out)


@pytest.mark.parametrize("layout", ["separate", "container"])
def test_console_scripts_as_processes(ros, data_dir, bundle, layout):
    """Each node its own process, or the segmenter, the composer and the monitor in one
    rcbht_container (the default layout), the composer fed directly: the primitives topic
    then has the anytime composer alone as subscriber."""
    import rclpy

    folder = data_dir / "SIM_HIRO_ONE_SA_ERROR_CHARAC" / "XX+x0.0074"
    params = str(ROOT / "config" / "monitor.yaml")
    together = ("primitive_segmenter", "behavior_composer", "failure_monitor")
    scripts = ([(n,) for n in together] if layout == "separate" else
               [("rcbht_container", *together)])
    scripts.append(("anytime_composer",))
    ready = ready_counts(() if layout == "separate" else together, GRAPH_READY)
    procs = [_spawn_args(s, "--params-file", params, domain=ros.domain_id) for s in scripts]
    try:
        got, _ = listen(ros)
        want = expected(bundle, [folder])
        # a node still starting when the player plays sees a fragment of the trial (a loaded
        # machine: 'trial-1' verdicts from the samples before the trial name reached it)
        probe = ros.add(rclpy.create_node("graph_probe", context=ros.context))
        assert wait_for_graph(probe, timeout=60, ready=ready) is not None, (
            _outputs(procs, [s[0] for s in scripts]))
        time.sleep(1.0)  # their discovery of each other may trail this view of it
        player = _spawn("wrench_player", "--params-file", params, "-p", f"trial:={folder}",
                        "-p", "rate:=5.0", domain=ros.domain_id)
        procs.append(player)
        assert ros.spin_until(lambda: len(got) >= len(want), timeout=60), (
            got, _outputs(procs, [s[0] for s in scripts] + ["wrench_player"]))
        assert split(got) == split(want)
        assert player.wait(timeout=10) == 0  # exit_when_done
    finally:
        results = [_stop(p, sig) for p, sig in zip(procs, (signal.SIGINT, signal.SIGTERM) * 3)
                   if p.poll() is None]
    for code, took in results:
        assert code == 0 and took < 1.5, (code, took)


def test_parameters_from_yaml_and_remapping(ros, tmp_path):
    import rclpy
    from rclpy.qos import ReliabilityPolicy

    yaml_file = tmp_path / "p.yaml"
    yaml_file.write_text("/**/primitive_segmenter:\n  ros__parameters:\n    wrench_qos: reliable\n")
    proc = _spawn("primitive_segmenter", "--params-file", str(yaml_file), "-r", "__ns:=/cell1",
                  "-r", "wrench:=/ft/wrench", domain=ros.domain_id)
    try:
        probe = ros.add(rclpy.create_node("probe", context=ros.context))

        def seen():
            subs = probe.get_subscriptions_info_by_topic("/ft/wrench")
            pubs = probe.get_publishers_info_by_topic("/cell1/rcbht/primitives")
            nodes = probe.get_node_names_and_namespaces()
            return subs and pubs and ("primitive_segmenter", "/cell1") in nodes
        assert ros.spin_until(seen, timeout=20)
        sub = probe.get_subscriptions_info_by_topic("/ft/wrench")[0]
        assert sub.qos_profile.reliability == ReliabilityPolicy.RELIABLE  # from the YAML
    finally:
        code, took = _stop(proc, signal.SIGTERM)
    assert code == 0 and took < 1.5


def test_monitor_refuses_bad_model(tmp_path, ros):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a bundle")
    proc = _spawn("failure_monitor", "-p", f"model:={bad}", domain=ros.domain_id)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 1
    assert "truncated or corrupt" in out and "Traceback" not in out  # one line says why
    player = _spawn("wrench_player", "-p", f"trial:={tmp_path / 'none'}", domain=ros.domain_id)
    out, _ = player.communicate(timeout=30)
    assert player.returncode == 1 and "Traceback" not in out
    assert f"[ERROR] [wrench_player]: {tmp_path / 'none'} not found" in out


def test_launch_files_parse():
    pytest.importorskip("launch", reason="ROS 2 launch is not installed (real ROS only)")
    pytest.importorskip("launch_ros", reason="launch_ros is not installed (real ROS only)")
    import importlib.util

    for name in ("monitor.launch.py", "replay.launch.py"):
        spec = importlib.util.spec_from_file_location(name, ROOT / "launch" / name)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        assert mod.generate_launch_description().entities


def test_use_sim_time_with_player_clock(ros, data_dir, bundle):
    """The player's /clock drives nodes started with use_sim_time; verdicts are unchanged."""
    from diagnostic_msgs.msg import DiagnosticArray

    folder = data_dir / "SIM_HIRO_ONE_SA_ERROR_CHARAC" / "XX"
    want = expected(bundle, [folder])
    got, _ = listen(ros)
    stamps = []
    probe = ros.add(__import__("rclpy").create_node("diag_probe", context=ros.context))
    probe.create_subscription(DiagnosticArray, "/diagnostics",
                              lambda a: stamps.append(a.header.stamp.sec), 10)
    sim = {"use_sim_time": True}
    ros.add(*build(ros.context, {
        "wrench_player": {"trial": str(folder), "rate": 5.0, "start_delay": 0.5,
                          "publish_clock": True},
        "primitive_segmenter": sim, "behavior_composer": sim, "anytime_composer": sim,
        "failure_monitor": sim}))
    assert ros.spin_until(lambda: len(got) >= len(want) and stamps, timeout=60)
    assert split(got) == split(want)
    assert stamps[0] > 0  # the monitor's clock followed /clock (sim time set)


@pytest.mark.parametrize("owner", ["behavior_composer", "anytime_composer"])
def test_layer_topics_from_either_composer(ros, data_dir, owner):
    """rcbht/composites and rcbht/behaviors come from the composer given a publish_period
    (the other has 0): the behavior_composer (closed primitives, one axis per tick) or the
    anytime_composer (every axis of its latest prefix encoding)."""
    import json

    import rclpy
    from std_msgs.msg import String

    from rcbht_monitor.nodes.qos import reliable

    folder = data_dir / "SIM_HIRO_ONE_SA_ERROR_CHARAC" / "XX"
    got: dict[str, list[dict]] = {"composites": [], "behaviors": []}
    probe = ros.add(rclpy.create_node("layer_probe", context=ros.context))
    for topic, rows in got.items():
        probe.create_subscription(String, TOPICS[topic],
                                  lambda m, rows=rows: rows.append(json.loads(m.data)),
                                  reliable(100))
    other = ({"behavior_composer", "anytime_composer"} - {owner}).pop()
    verdicts, _ = listen(ros)
    ros.add(*build(ros.context, {
        "wrench_player": {"trial": str(folder), "rate": 4.0, "start_delay": 0.5},
        owner: {"publish_period": 0.2}, other: {"publish_period": 0.0}}))
    six = {"Fx", "Fy", "Fz", "Mx", "My", "Mz"}
    # one axis per tick (period / 6): the last ones may follow the trial's end verdict
    assert ros.spin_until(lambda: any(v["checkpoint"] == "end" for v in verdicts) and all(
        {m["axis"] for m in rows} == six for rows in got.values()), timeout=60)
    axes = {m["axis"] for m in got["composites"]}
    assert axes == six, axes
    assert {m["axis"] for m in got["behaviors"]} == axes
    assert all(m["trial"] == "SIM_HIRO_ONE_SA_ERROR_CHARAC/XX" for m in got["composites"])
    labels = {c["label"] for m in got["composites"] for c in m["composites"]}
    assert labels and labels <= {"a", "i", "d", "k", "pc", "nc", "c", "u", "n", "z"}


def test_executor_parameter(ros, monkeypatch):
    """`executor` picks the events executor only when every node of the process asks for it,
    falls back to the single-threaded one where rclpy has none, refuses unknown names; the
    segmenter polls its inputs from a node of their own under the events executor only."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from rcbht_monitor.nodes.behavior_composer import BehaviorComposer
    from rcbht_monitor.nodes.failure_monitor import FailureMonitor
    from rcbht_monitor.nodes.primitive_segmenter import PrimitiveSegmenter
    from rcbht_monitor.nodes.spinning import make_executor

    def node(cls, **params):
        return ros.add(cls(context=ros.context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()]))

    composer, monitor = node(BehaviorComposer), node(FailureMonitor)
    events = make_executor([composer, monitor], ros.context)
    assert type(events).__name__ == "EventsExecutor"
    events.shutdown()
    single = node(FailureMonitor, executor="single")
    assert isinstance(make_executor([composer, single], ros.context), SingleThreadedExecutor)
    polled, direct = node(PrimitiveSegmenter), node(PrimitiveSegmenter, executor="single")
    assert polled.inputs.get_name() == "primitive_segmenter_input" and direct.inputs is None
    # the state topic twice: latched and volatile (test_state_publisher_of_either_durability)
    states = ["/controller_state"] * 2
    assert [s.topic_name for s in polled.polled] == ["/rcbht/trial", *states, "/wrench"]
    # the executor spins only the announcements' wake-ups (test_announcements_wake_the_poll)
    assert [s.topic_name for s in polled.subscriptions] == ["/rcbht/trial", *states]
    assert len(list(direct.subscriptions)) == 4
    monkeypatch.setitem(sys.modules, "rclpy.experimental", None)  # an rclpy without it
    assert isinstance(make_executor([composer], ros.context), SingleThreadedExecutor)
    assert node(PrimitiveSegmenter, executor="events").inputs is None  # callbacks there
    with pytest.raises(ValueError, match="executor"):
        make_executor([node(BehaviorComposer, executor="multi")], ros.context)


@pytest.mark.parametrize("durability", ["latched", "volatile"])
def test_announcements_wake_the_poll(ros, durability):
    """A state message wakes the segmenter's poll at once: with a poll period of an hour
    only those wake-ups take the inputs, and every state still gets its checkpoint, once --
    from a controller publishing latched (it matches all four state subscriptions) or with
    default QoS, volatile (it matches the two volatile ones)."""
    import json

    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from rcbht_monitor.nodes.primitive_segmenter import PrimitiveSegmenter
    from rcbht_monitor.nodes.qos import reliable, wrench_qos

    seg = ros.add(PrimitiveSegmenter(context=ros.context, parameter_overrides=[
        Parameter("poll_period", value=3600.0), Parameter("startup_hold", value=0.0)]))
    assert seg.inputs is not None, "no events executor in this rclpy: nothing polled"
    driver = ros.add(rclpy.create_node("driver", context=ros.context))
    got: list[str] = []
    flags: list[str] = []

    def on_primitives(m: String) -> None:
        msg = json.loads(m.data)
        got.append(msg.get("checkpoint", ""))
        flags.extend(msg.get("flags", []))

    driver.create_subscription(String, TOPICS["primitives"], on_primitives, reliable())
    wrench = driver.create_publisher(WrenchStamped, TOPICS["wrench"], wrench_qos("reliable", 100))
    qos, matched = (latched(10), 4) if durability == "latched" else (10, 2)
    state = driver.create_publisher(String, TOPICS["state"], qos)
    assert ros.spin_until(lambda: wrench.get_subscription_count() == 1
                          and state.get_subscription_count() == matched, timeout=10)
    k = 0

    def samples(n: int) -> None:
        nonlocal k
        for _ in range(n):
            msg = WrenchStamped()
            msg.header.stamp.nanosec = 5_000_000 * k
            msg.wrench.force.x = 0.1 * k
            wrench.publish(msg)
            k += 1

    for name, n in (("approach", 20), ("rotation", 5), ("end", 0)):
        state.publish(String(data=name))
        samples(n)
        ros.spin_until(lambda: False, timeout=0.2)
    state.publish(String(data="approach"))  # a wake-up applies the end after end_hold
    assert ros.spin_until(lambda: "end" in got, timeout=10), got
    assert [c for c in got if c] == ["approach", "rotation", "end"]
    assert not [f for f in flags if f.startswith("repeated-state")], flags  # each taken once


@pytest.mark.parametrize("executor", ["events", "single"])
def test_segmenter_input_modes_give_the_verdicts_of_predict(ros, data_dir, bundle, executor):
    """Polled inputs (the events executor's way) and input callbacks (single-threaded) land
    every state exactly: the verdicts over DDS equal `rcbht predict`."""
    folders = pick(data_dir, {"SIM_HIRO_ONE_SA_SUCCESS": 1, "SIM_HIRO_ONE_SA_ERROR_CHARAC": 2})
    want = expected(bundle, folders)
    got, _ = listen(ros)
    ros.add(*build(ros.context, {"primitive_segmenter": {"executor": executor},
                                 "wrench_player": {"trial": os.pathsep.join(map(str, folders)),
                                                   "rate": 4.0, "start_delay": 0.5}}))
    assert ros.spin_until(lambda: len(got) >= len(want), timeout=90), (len(got), len(want))
    assert split(got) == split(want)
    assert all(v["complete"] for v in got)


def _thread_nices(pid):
    tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    return {t: os.getpriority(os.PRIO_PROCESS, t) for t in tids}


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs Linux /proc")
def test_nice_applies_to_every_thread_of_the_process():
    """`nice` reaches every thread, DDS's included (os.nice alone would change one), and the
    anytime composer runs at nice 10 by default; a bad realtime_priority stops the node."""
    base = os.getpriority(os.PRIO_PROCESS, 0)
    if base + 10 > 19:  # nice is capped at 19: +5 and +10 could not be told apart
        pytest.skip(f"the tests run at nice {base}; this one needs nice <= 9")
    domain = next_domain()
    procs = [_spawn("failure_monitor", "-p", "nice:=5", domain=domain),
             _spawn("anytime_composer", domain=domain)]
    try:
        deadline = time.monotonic() + 20
        nices: list[dict] = [{}, {}]
        while time.monotonic() < deadline:
            nices = [_thread_nices(p.pid) for p in procs]
            if all(len(n) > 3 and set(n.values()) == {base + k} for n, k in zip(nices, (5, 10))):
                break
            time.sleep(0.2)
        assert [set(n.values()) for n in nices] == [{base + 5}, {base + 10}], nices
        assert all(len(n) > 3 for n in nices)  # the executor's thread and the DDS threads
    finally:
        for p in procs:
            _stop(p)
    bad = _spawn("failure_monitor", "-p", "realtime_priority:=120", domain=domain)
    out, _ = bad.communicate(timeout=30)
    assert bad.returncode != 0 and "realtime_priority" in out and "0-99" in out


def test_success_only_bundle_over_dds(ros, data_dir, tmp_path):
    """A bundle trained on successes alone (docs/first-day.md): the failure monitor runs it
    unchanged, its verdicts equal predict's with `decision` success-only, and a failure unlike
    every success latches the alarm."""
    from rcbht_monitor.features.checkpoints import encode_trials
    from rcbht_monitor.learn.bundle import load_bundle
    from rcbht_monitor.learn.training import train_bundle
    from rcbht_monitor.taxonomy import load_config

    cfg = load_config("online")
    successes = pick(data_dir, {"SIM_HIRO_ONE_SA_SUCCESS": 12})
    path = tmp_path / "day1.npz"
    train_bundle(encode_trials(successes, cfg), cfg).save(path)
    folders = [successes[0], data_dir / "SIM_HIRO_ONE_SA_ERROR_CHARAC" / "XX+x0.0074"]
    want = expected(load_bundle(path), folders)
    got, alarms = listen(ros)
    ros.add(*build(ros.context, {"wrench_player": {"trial": os.pathsep.join(map(str, folders)),
                                                   "rate": 4.0, "start_delay": 0.5},
                                 "failure_monitor": {"model": str(path)}}))
    assert ros.spin_until(lambda: len(got) >= len(want), timeout=60), (len(got), len(want))
    assert split(got) == split(want)
    assert {v["decision"] for v in got} == {"success-only"}
    assert any(v["outcome"] == "failure" for v in want if v["trial"].endswith("XX+x0.0074"))
    ros.spin_until(lambda: bool(alarms) and alarms[-1], timeout=5)
    assert alarms and alarms[-1]
