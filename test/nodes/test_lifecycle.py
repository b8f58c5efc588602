"""Managed (lifecycle) nodes over real DDS, driven through their ``change_state`` /
``get_state`` services as a lifecycle manager (or ``ros2 lifecycle set``) would: configure and
activate give the verdicts of `rcbht predict`; a bad bundle fails configure with the reason; a
deactivate mid-trial ends the trial interrupted and says STALE with the reason; reactivated,
the next trial is exact; cleanup and shutdown release every topic."""

from __future__ import annotations

import os
import subprocess

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed (pip install .[ros])")
pytest.importorskip("rclpy.lifecycle", reason="this rclpy has no lifecycle nodes")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from benchmarks.ros_graph import split  # noqa: E402
from rcbht_monitor.io.trials import load_trial  # noqa: E402
from rcbht_monitor.nodes.all_in_one import FACTORIES  # noqa: E402
from rcbht_monitor.nodes.behavior_composer import ANYTIME_PARAMS, BehaviorComposer  # noqa: E402
from rcbht_monitor.nodes.failure_monitor import FailureMonitor  # noqa: E402
from rcbht_monitor.nodes.lifecycle import STATUS, managed  # noqa: E402
from rcbht_monitor.nodes.paths import bindir  # noqa: E402
from rcbht_monitor.nodes.primitive_segmenter import PrimitiveSegmenter  # noqa: E402
from rcbht_monitor.nodes.qos import latched  # noqa: E402
from rcbht_monitor.nodes.topics import TOPICS  # noqa: E402
from rcbht_monitor.nodes.trial_recorder import TrialRecorderNode  # noqa: E402
from rcbht_monitor.nodes.verdicts import parse_status  # noqa: E402

from conftest import ROOT  # noqa: E402
from helpers.chain import SIM_F, SIM_S  # noqa: E402

BIN = bindir()
CHAIN = ("primitive_segmenter", "behavior_composer", "anytime_composer", "failure_monitor")
GO = (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE)


class Manager:
    """A lifecycle client: one node calling ``/<node>/change_state`` and ``get_state``."""

    def __init__(self, ros) -> None:
        import rclpy

        self.ros = ros
        self.node = ros.add(rclpy.create_node("lifecycle_manager", context=ros.context))
        self.clients: dict[tuple[str, str], object] = {}

    def _call(self, name: str, srv, kind: str, request):
        key = (name, kind)
        if key not in self.clients:
            self.clients[key] = self.node.create_client(srv, f"/{name}/{kind}")
        client = self.clients[key]
        assert self.ros.spin_until(client.service_is_ready, timeout=30), f"no /{name}/{kind}"
        future = client.call_async(request)
        assert self.ros.spin_until(future.done, timeout=60), f"/{name}/{kind}: no reply"
        return future.result()

    def change(self, name: str, transition: int) -> bool:
        """The transition's result: True when it succeeded."""
        request = ChangeState.Request(transition=Transition(id=transition))
        return self._call(name, ChangeState, "change_state", request).success

    def state(self, name: str) -> str:
        return self._call(name, GetState, "get_state", GetState.Request()).current_state.label

    def go(self, names, transitions=GO) -> None:
        for t in transitions:
            for n in names:
                assert self.change(n, t), (n, t)


def chain(ros, overrides: dict[str, dict] | None = None) -> list:
    """The four processing nodes, managed, in this test's executor."""
    classes = {"primitive_segmenter": (PrimitiveSegmenter, ()),
               "behavior_composer": (BehaviorComposer, ()),
               "anytime_composer": (BehaviorComposer, ("anytime_composer", ANYTIME_PARAMS)),
               "failure_monitor": (FailureMonitor, ())}
    nodes = []
    for name in CHAIN:
        cls, args = classes[name]
        params = [Parameter(k, value=v) for k, v in (overrides or {}).get(name, {}).items()]
        nodes.append(ros.add(managed(cls)(*args, context=ros.context,
                                          parameter_overrides=params)))
    return nodes


def player(ros, folder, rate: float = 4.0):
    return ros.add(FACTORIES["wrench_player"](context=ros.context, parameter_overrides=[
        Parameter("trial", value=str(folder)), Parameter("rate", value=rate),
        Parameter("start_delay", value=0.5)]))


def listen(ros):
    """Verdicts as raw statuses and parsed, and the ``rcbht: lifecycle`` statuses."""
    import rclpy

    raw: list[DiagnosticStatus] = []
    life: list[DiagnosticStatus] = []
    node = ros.add(rclpy.create_node("listener", context=ros.context))
    node.create_subscription(DiagnosticStatus, TOPICS["verdict"], raw.append, latched(10))

    def on_diag(arr: DiagnosticArray) -> None:
        life.extend(st for st in arr.status if st.name == STATUS)
    node.create_subscription(DiagnosticArray, TOPICS["diagnostics"], on_diag, 100)
    return raw, life, node


def subscribers(probe, key: str) -> int:
    return probe.count_subscribers(TOPICS[key])


def test_managed_chain_gives_the_verdicts_of_predict(ros, data_dir, bundle):
    """Unconfigured and inactive nodes take nothing; configured and activated through the
    services they give `rcbht predict`'s verdicts."""
    nodes = chain(ros)
    raw, life, probe = listen(ros)
    mgr = Manager(ros)
    assert [mgr.state(n) for n in CHAIN] == ["unconfigured"] * 4
    assert all(n.core is None for n in nodes)
    mgr.go(CHAIN, GO[:1])
    assert [mgr.state(n) for n in CHAIN] == ["inactive"] * 4
    ros.spin_until(lambda: False, timeout=0.5)  # graph updates
    assert subscribers(probe, "wrench") == subscribers(probe, "summary") == 0
    mgr.go(CHAIN, GO[1:])
    assert [mgr.state(n) for n in CHAIN] == ["active"] * 4
    assert ros.spin_until(lambda: subscribers(probe, "wrench") and subscribers(probe, "summary")
                          and subscribers(probe, "prefix"), timeout=20)
    folder = data_dir / SIM_F
    want = bundle.predict_trial(load_trial(folder))
    player(ros, folder)
    assert ros.spin_until(lambda: len(raw) >= len(want), timeout=60), (len(raw), len(want))
    assert split([parse_status(st) for st in raw]) == split(want)
    assert {st.hardware_id for st in life if st.level == DiagnosticStatus.OK} == {
        f"/{n}" for n in CHAIN}  # each said active


def test_deactivate_mid_trial_then_the_next_trial_is_exact(ros, data_dir, bundle):
    """The segmenter deactivated mid-trial ends it: the running state and the trial end
    come WARN, flagged interrupted:deactivated; it says STALE with the reason and takes
    nothing more; activated again, the next trial's verdicts equal `rcbht predict`."""
    nodes = chain(ros)
    raw, life, probe = listen(ros)
    mgr = Manager(ros)
    mgr.go(CHAIN)
    assert ros.spin_until(lambda: subscribers(probe, "wrench") and subscribers(probe, "prefix"),
                          timeout=20)
    first = player(ros, data_dir / SIM_S, rate=1.0)  # 10 s, four states
    assert ros.spin_until(lambda: [st for st in raw if st.name != "rcbht: alarm"], timeout=60)
    assert mgr.change("primitive_segmenter", Transition.TRANSITION_DEACTIVATE)
    assert mgr.state("primitive_segmenter") == "inactive"
    assert not first.done.is_set(), "the trial ended before the deactivate: nothing tested"
    assert ros.spin_until(lambda: any(st.name == "rcbht: end" for st in raw), timeout=20)
    got = [parse_status(st) for st in raw]
    cut = [(st, v) for st, v in zip(raw, got) if "interrupted:deactivated" in v["flags"]]
    assert cut and cut[-1][1]["checkpoint"] == "end", [(v["checkpoint"], v["flags"]) for v in got]
    assert all(st.level == DiagnosticStatus.WARN and not v["complete"] for st, v in cut)
    stale = [st for st in life if st.hardware_id == "/primitive_segmenter"
             and st.level == DiagnosticStatus.STALE]
    assert stale and "deactivated" in stale[-1].message and "no verdicts" in stale[-1].message
    assert {kv.key: kv.value for kv in stale[-1].values}["state"] == "inactive"
    assert subscribers(probe, "wrench") == 0 or ros.spin_until(
        lambda: subscribers(probe, "wrench") == 0, timeout=10)
    assert nodes[0].inputs is None  # the input node is gone too
    assert ros.spin_until(first.done.is_set, timeout=60)  # the rest of the trial: unheard
    n = len(raw)
    ros.spin_until(lambda: False, timeout=1.0)
    assert len(raw) == n, "verdicts after the deactivate"
    assert mgr.change("primitive_segmenter", Transition.TRANSITION_ACTIVATE)
    assert ros.spin_until(lambda: subscribers(probe, "wrench"), timeout=20)
    folder = data_dir / SIM_F
    want = bundle.predict_trial(load_trial(folder))
    player(ros, folder)
    assert ros.spin_until(lambda: sum(parse_status(st)["trial"] == want[0]["trial"]
                                      for st in raw[n:]) >= len(want), timeout=60)
    assert split([parse_status(st) for st in raw[n:]]) == split(want)


def test_bad_bundle_fails_configure_with_the_reason(ros, tmp_path):
    """A bundle that does not load, or one of another task: configure fails, the node stays
    unconfigured, the reason is on /diagnostics (ERROR) and the log; a good one then
    configures (another node: the model parameter of an unconfigured node may change)."""
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a bundle")
    other = ROOT / "config" / "tasks" / "press_fit_demo.yaml"
    raw, life, _ = listen(ros)
    mgr = Manager(ros)
    for name, params, says in (("bad_file", {"model": str(bad)}, "truncated or corrupt"),
                               ("other_task", {"task": str(other)}, "press_fit_demo")):
        node = ros.add(managed(FailureMonitor)(
            context=ros.context, cli_args=["--ros-args", "-r", f"__node:={name}"],
            parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]))
        node_name = node.get_name()
        assert node_name == name
        assert not mgr.change(node_name, Transition.TRANSITION_CONFIGURE)
        assert mgr.state(node_name) == "unconfigured"
        assert ros.spin_until(lambda: any(st.level == DiagnosticStatus.ERROR for st in life),
                              timeout=10)
        error = [st for st in life if st.level == DiagnosticStatus.ERROR][-1]
        assert error.message.startswith("configure failed: ") and says in error.message, (
            error.message)
        assert not mgr.change(node_name, Transition.TRANSITION_ACTIVATE)  # not from there
        assert node.core is None and node.bundle is None
        life.clear()
        ros.executor.remove_node(node)
        node.destroy_node()
    good = ros.add(managed(FailureMonitor)(context=ros.context))
    assert mgr.change(good.get_name(), Transition.TRANSITION_CONFIGURE)
    assert mgr.state(good.get_name()) == "inactive"


def test_cleanup_and_shutdown_release_everything(ros, tmp_path):
    """Deactivated, cleaned up, shut down: no publisher or subscription of the node is left
    (nor its input node); cleaned up it configures again; shut down it is finalized."""
    seg = ros.add(managed(PrimitiveSegmenter)(context=ros.context))
    rec = ros.add(managed(TrialRecorderNode)(context=ros.context, parameter_overrides=[
        Parameter("output", value=str(tmp_path / "rec"))]))
    _, life, probe = listen(ros)
    mgr = Manager(ros)
    names = ("primitive_segmenter", "trial_recorder")

    def own_topics() -> set[str]:
        mine = {"/primitive_segmenter", "/trial_recorder", "/primitive_segmenter_input",
                "/trial_recorder_input"}
        out = set()
        for topic, _ in probe.get_topic_names_and_types():
            for info in (*probe.get_publishers_info_by_topic(topic),
                         *probe.get_subscriptions_info_by_topic(topic)):
                fq = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                if fq in mine and not topic.endswith(("parameter_events", "rosout",
                                                      "transition_event", "/diagnostics")):
                    out.add(f"{info.node_name} {topic}")
        return out

    for _ in range(2):  # configure, activate, deactivate, cleanup: twice
        mgr.go(names)
        assert ros.spin_until(lambda: "primitive_segmenter_input /wrench" in own_topics()
                              and "trial_recorder_input /wrench" in own_topics(), timeout=20)
        assert (tmp_path / "rec").is_dir()
        mgr.go(names, (Transition.TRANSITION_DEACTIVATE, Transition.TRANSITION_CLEANUP))
        assert [mgr.state(n) for n in names] == ["unconfigured"] * 2
        assert ros.spin_until(lambda: not own_topics(), timeout=20), own_topics()
        assert seg.core is None and seg.inputs is None and rec.inputs is None
    mgr.go(names)
    assert mgr.change("primitive_segmenter", Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert mgr.change("trial_recorder", Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert [mgr.state(n) for n in names] == ["finalized"] * 2
    assert ros.spin_until(lambda: not own_topics(), timeout=20), own_topics()
    assert seg.finalized and rec.finalized
    said = [{kv.key: kv.value for kv in st.values}["state"] for st in life
            if st.hardware_id == "/primitive_segmenter"]
    assert said[-1] == "finalized" and "unconfigured" in said and "active" in said


def test_managed_console_scripts(ros, tmp_path):
    """``--managed``: each node's process starts unconfigured (no input topic taken),
    configures and activates through its services; the monitor refuses a bad bundle at
    configure (one error line, no traceback) and keeps running; shut down, every process
    exits 0."""
    import rclpy

    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a bundle")
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros.domain_id))
    scripts = {"primitive_segmenter": [], "behavior_composer": [], "anytime_composer": [],
               "failure_monitor": ["-p", f"model:={bad}"],
               "trial_recorder": ["-p", f"output:={tmp_path / 'rec'}"]}
    procs = {n: subprocess.Popen([str(BIN / n), "--managed", "--ros-args", *a], env=env,
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for n, a in scripts.items()}
    try:
        mgr = Manager(ros)
        probe = ros.add(rclpy.create_node("probe", context=ros.context))
        assert [mgr.state(n) for n in scripts] == ["unconfigured"] * 5
        assert subscribers(probe, "wrench") == 0 and subscribers(probe, "primitives") == 0
        assert not mgr.change("failure_monitor", Transition.TRANSITION_CONFIGURE)
        assert mgr.state("failure_monitor") == "unconfigured"
        others = [n for n in scripts if n != "failure_monitor"]
        mgr.go(others)
        assert ros.spin_until(lambda: subscribers(probe, "wrench") == 2  # segmenter, recorder
                              and subscribers(probe, "primitives") == 2, timeout=30)
        for n in others:
            assert mgr.change(n, Transition.TRANSITION_ACTIVE_SHUTDOWN), n
        assert mgr.change("failure_monitor", Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
        outs = {n: p.communicate(timeout=20)[0] for n, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.communicate()
    assert {n: p.returncode for n, p in procs.items()} == dict.fromkeys(scripts, 0), outs
    assert "configure failed: " in outs["failure_monitor"]
    assert "truncated or corrupt" in outs["failure_monitor"]
    assert "Traceback" not in "".join(outs.values()), outs


def test_recorder_deactivated_mid_trial_closes_its_bag_incomplete(ros, tmp_path):
    """``trial_recorder --managed`` deactivated during a trial: the bag is closed, readable,
    marked incomplete; STALE with the reason; activated again it records on."""
    import csv
    import time

    pytest.importorskip("mcap_ros2.reader", reason="mcap-ros2-support is not installed")
    from benchmarks.record import TASK, Publisher, read_bag

    out = tmp_path / "trials"
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros.domain_id))
    proc = subprocess.Popen([str(BIN / "trial_recorder"), "--managed", "--ros-args", "-p",
                             f"output:={out}", "-p", f"task:={TASK}"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    _, life, _ = listen(ros)
    pub = Publisher(ros.context)
    try:
        mgr = Manager(ros)
        mgr.go(["trial_recorder"])
        assert pub.wait_for_recorder()
        time.sleep(1.0)
        pub.start(8.0)  # into the first (10 s) trial
        while len(pub.trials) < 1 or len(pub.trials[0].stamps) < 3000:
            time.sleep(0.05)
        assert mgr.change("trial_recorder", Transition.TRANSITION_DEACTIVATE)
        assert ros.spin_until(lambda: (out / "LABELS.csv").is_file(), timeout=10)
        assert mgr.change("trial_recorder", Transition.TRANSITION_ACTIVATE)
        assert mgr.change("trial_recorder", Transition.TRANSITION_ACTIVE_SHUTDOWN)
        output, _ = proc.communicate(timeout=20)
    finally:
        pub.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, output
    (bag,) = [b for b in out.iterdir() if b.is_dir()]
    got, sent = read_bag(bag), pub.trials[0]
    assert 3000 <= len(got.stamps) < len(sent.stamps)
    assert got.stamps == sent.stamps[:len(got.stamps)]
    with (out / "LABELS.csv").open(newline="") as fh:
        (row,) = csv.DictReader(fh)
    assert row["trial"] == bag.name and row["note"].startswith("incomplete: the recorder stopped")
    stale = [st for st in life if st.level == DiagnosticStatus.STALE]
    assert any("deactivated" in st.message for st in stale), [st.message for st in life]


def test_the_container_refuses_managed_nodes():
    proc = subprocess.run([str(BIN / "rcbht_container"), "--managed", "failure_monitor"],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and "one per process" in proc.stderr


def test_inactive_monitor_judges_nothing_and_activates_with_a_new_model(ros, data_dir, bundle,
                                                                        tmp_path):
    """A deactivated monitor publishes no verdict while a trial plays; a model set over DDS
    meanwhile (checked at once) judges from its activation on: the next trial's verdicts
    are the new bundle's `rcbht predict`, each naming it."""
    from rcbht_monitor.learn.bundle import load_bundle

    from helpers.decisions import with_thresholds
    from helpers.params import set_remote

    path = tmp_path / "never_confident.npz"
    with_thresholds(bundle, fail=1.0, anytime=True).save(path)
    chain(ros)
    raw, life, probe = listen(ros)
    mgr = Manager(ros)
    mgr.go(CHAIN)
    assert ros.spin_until(lambda: subscribers(probe, "summary") and subscribers(probe, "prefix"),
                          timeout=20)
    assert mgr.change("failure_monitor", Transition.TRANSITION_DEACTIVATE)
    (res,) = set_remote(ros, mgr.node, "failure_monitor", model=str(path))
    assert res.successful, res.reason
    first = player(ros, data_dir / SIM_F)
    assert ros.spin_until(first.done.is_set, timeout=60)
    ros.spin_until(lambda: False, timeout=1.0)
    assert not raw, "a verdict from an inactive monitor"
    stale = [st for st in life if st.hardware_id == "/failure_monitor"
             and st.level == DiagnosticStatus.STALE]
    assert stale and "deactivated" in stale[-1].message
    assert mgr.change("failure_monitor", Transition.TRANSITION_ACTIVATE)
    assert ros.spin_until(lambda: subscribers(probe, "summary") == 1, timeout=20)
    want = load_bundle(path).predict_trial(load_trial(data_dir / SIM_S))

    def of_trial() -> list[DiagnosticStatus]:  # (the latched summaries of the first trial
        # come again, flagged reissued, as after a restart)
        return [st for st in raw if st.hardware_id == want[0]["trial"]]
    player(ros, data_dir / SIM_S)
    assert ros.spin_until(lambda: len(of_trial()) >= len(want), timeout=60)
    assert split([parse_status(st) for st in of_trial()]) == split(want)
    models = {kv.value for st in of_trial() for kv in st.values if kv.key == "model"}
    assert len(models) == 1 and models.pop().startswith(str(path)), models
