"""Node parameters: declared once with descriptors, config/monitor.yaml generated from the
declarations; run-time changes over DDS (the SetParameters service ``ros2 param set`` calls)
applied or refused with the reason; the failure monitor's live model swap."""

from __future__ import annotations

import os

import pytest
import yaml

pytest.importorskip("rclpy", reason="rclpy is not installed (pip install .[ros])")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402

from benchmarks.ros_graph import split  # noqa: E402
from rcbht_monitor import cli  # noqa: E402
from rcbht_monitor.io.trials import load_trial  # noqa: E402
from rcbht_monitor.learn.bundle import load_bundle  # noqa: E402
from rcbht_monitor.nodes.all_in_one import build  # noqa: E402
from rcbht_monitor.nodes.parameters import Param, watch  # noqa: E402
from rcbht_monitor.nodes.params_file import node_params, yaml_text  # noqa: E402
from rcbht_monitor.nodes.processes import ready_counts, stop_processes, wait_for_graph  # noqa: E402
from rcbht_monitor.nodes.qos import latched  # noqa: E402
from rcbht_monitor.nodes.topics import TOPICS  # noqa: E402
from rcbht_monitor.nodes.verdicts import parse_status  # noqa: E402

from conftest import ROOT  # noqa: E402
from helpers.chain import BIN, SIM_F, SIM_S  # noqa: E402
from helpers.decisions import with_thresholds  # noqa: E402
from helpers.params import get_remote, set_remote  # noqa: E402

YAML = ROOT / "config" / "monitor.yaml"


def test_monitor_yaml_is_generated_from_the_declarations():
    assert YAML.read_text() == yaml_text(), (
        "config/monitor.yaml differs from the nodes' declarations: rewrite it with "
        "`make params`")
    loaded = yaml.safe_load(YAML.read_text())  # what --params-file gives each node
    tables = node_params()
    assert list(loaded) == [f"/**/{n}" for n in tables]
    for name, params in tables.items():
        values = loaded[f"/**/{name}"]["ros__parameters"]
        assert values == {p.name: p.default for p in params}, name
        assert all(type(values[p.name]) is type(p.default) for p in params), name


def test_declared_with_descriptors(ros, tmp_path):
    """Every node's parameters carry their description, range and read-only flag; a table
    whose run-time parameter has no handler is refused (it would be ignored)."""
    from rclpy.parameter import Parameter

    from rcbht_monitor.nodes.trial_recorder import TrialRecorderNode

    nodes = build(ros.context, with_player=False)
    nodes.append(TrialRecorderNode(context=ros.context, parameter_overrides=[
        Parameter("output", value=str(tmp_path / "rec"))]))
    ros.add(*nodes)
    tables = node_params()
    for node in nodes:
        for p in tables[node.get_name()]:
            d = node.describe_parameter(p.name)
            assert d.description == p.full_description() and p.description, (node, p.name)
            assert d.read_only == (not p.runtime), (node.get_name(), p.name)
            if p.low is not None and isinstance(p.default, float):
                assert d.floating_point_range[0].from_value == p.low
            if p.runtime:  # its handler takes a valid value (the default, again)
                [res] = node.set_parameters([Parameter(p.name, value=p.default)])
                assert res.successful, (node.get_name(), p.name, res.reason)
    seg = nodes[0]
    assert seg.describe_parameter("realtime_priority").integer_range[0].to_value == 99
    with pytest.raises(ValueError, match="handlers"):
        watch(seg, [Param("x", 1.0, "a run-time parameter", runtime="applied")], {})


@pytest.fixture
def client(ros):
    import rclpy

    return ros.add(rclpy.create_node("param_client", context=ros.context))


@pytest.fixture(scope="module")
def other_task_bundle(tmp_path_factory):
    """A bundle trained on the synthetic press_fit_demo task (another task than HIRO's)."""
    folder = tmp_path_factory.mktemp("other_task") / "demo"
    assert cli.main(["demo-task", str(folder), "--trials", "3"]) == 0
    out = folder / "model.npz"
    assert cli.main(["train", "--task", str(folder / "task.yaml"), "--labels",
                     str(folder / "labels.csv"), "-o", str(out), "--no-search",
                     "--quiet"]) == 0
    return out


def test_refused_changes_leave_the_monitor_as_it_was(ros, client, tmp_path,
                                                     other_task_bundle):
    """A corrupt bundle, a bundle of another task, a read-only parameter, a value out of
    range: each set fails with the reason, the parameter and the model stay; then a valid
    bundle is taken (for the next trial)."""
    from rcbht_monitor.nodes.failure_monitor import FailureMonitor

    mon = ros.add(FailureMonitor(context=ros.context))
    shipped = mon.core.current
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"not a bundle")
    refused = {
        "model": [(str(corrupt), "truncated or corrupt"),
                  (str(tmp_path / "none.npz"), "not found"),
                  (str(other_task_bundle), "trained for task 'press_fit_demo'")],
        "task": [("config/tasks/hiro_snap.yaml", "read-only")],
        "realtime_priority": [(50, "read-only")],
        "executor": [("single", "read-only")],
    }
    for name, cases in refused.items():
        for value, reason in cases:
            [res] = set_remote(ros, client, "failure_monitor", **{name: value})
            assert not res.successful and reason in res.reason, (name, value, res.reason)
            if name == "model":
                assert res.reason.startswith("model not changed: ")
    assert get_remote(ros, client, "failure_monitor", "model", "task") == ["", ""]
    assert mon.core.current is shipped and mon.core.pending is None
    new = tmp_path / "other.npz"
    with_thresholds(shipped, fail=1.0).save(new)
    [res] = set_remote(ros, client, "failure_monitor", model=str(new))
    assert res.successful, res.reason
    assert get_remote(ros, client, "failure_monitor", "model") == [str(new)]
    assert mon.core.pending.file_sha256 == load_bundle(new).file_sha256
    assert mon.core.current is shipped  # until the next trial starts


def _listen(ros):
    """Verdicts (with the model that judged them) and the monitor's ``rcbht: model``
    statuses."""
    import rclpy

    verdicts, models = [], []
    node = ros.add(rclpy.create_node("swap_listener", context=ros.context))

    def on_verdict(st: DiagnosticStatus) -> None:
        v = parse_status(st)
        v["model"] = {kv.key: kv.value for kv in st.values}["model"]
        verdicts.append(v)

    def on_diag(arr: DiagnosticArray) -> None:
        models.extend({"message": st.message, **{kv.key: kv.value for kv in st.values}}
                      for st in arr.status if st.name == "rcbht: model")

    node.create_subscription(DiagnosticStatus, TOPICS["verdict"], on_verdict, latched(10))
    node.create_subscription(DiagnosticArray, TOPICS["diagnostics"], on_diag, 100)
    return verdicts, models


TOGETHER = ("primitive_segmenter", "behavior_composer", "failure_monitor")
GRAPH_READY = {"trial": 1, "wrench": 1, "state": 3, "primitives": 2, "summary": 1, "prefix": 1}


def _start(ros, layout: str, player: dict) -> tuple[list, list]:
    """The graph with the player's parameters: in this process (``build``, the monitor beside
    the composer as in rcbht_container) or as processes (the segmenter, composer and monitor
    in one ``rcbht_container``, the anytime composer and the player apart). Returns (nodes,
    processes)."""
    import subprocess

    import rclpy

    if layout == "in_process":
        nodes = build(ros.context, {"wrench_player": player})
        ros.add(*nodes)
        return nodes, []
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros.domain_id))
    ros_args = ["--ros-args", "--params-file", str(YAML)]
    procs = [subprocess.Popen([str(BIN / c[0]), *c[1:], *ros_args], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for c in (("rcbht_container", *TOGETHER), ("anytime_composer",))]
    probe = ros.add(rclpy.create_node("graph_probe", context=ros.context))
    ready = ready_counts(TOGETHER, GRAPH_READY)
    assert wait_for_graph(probe, timeout=60, ready=ready) is not None
    ros.spin_until(lambda: False, timeout=1.0)  # their discovery of each other may trail
    settings = [x for k, v in player.items() for x in ("-p", f"{k}:={v}")]
    procs.append(subprocess.Popen([str(BIN / "wrench_player"), *ros_args, *settings], env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    return [], procs


@pytest.mark.parametrize("layout", ["in_process", "container"])
def test_model_swapped_mid_trial_over_dds(ros, client, data_dir, bundle, tmp_path, layout):
    """The model set during trial A, the monitor beside the composer (in this process, or in
    an rcbht_container process): A's verdicts all from the old bundle, B's from the new one,
    each as `rcbht predict` gives them with that bundle, none lost or doubled; the swap on
    /diagnostics with both SHA-256."""
    a, b = data_dir / SIM_S, data_dir / SIM_F
    path = tmp_path / "never_confident.npz"
    with_thresholds(bundle, fail=1.0).save(path)
    new = load_bundle(path)
    want_a = bundle.predict_trial(load_trial(a))
    want_b = new.predict_trial(load_trial(b))
    assert split(want_b) != split(bundle.predict_trial(load_trial(b)))  # told apart
    got, models = _listen(ros)
    nodes, procs = _start(ros, layout, {"trial": os.pathsep.join(map(str, (a, b))),
                                        "rate": 2.0, "start_delay": 0.5, "trial_gap": 2.0})
    try:
        assert ros.spin_until(lambda: got, timeout=60)  # A's first verdict: A is running
        [res] = set_remote(ros, client, "failure_monitor", model=str(path))
        assert res.successful, res.reason
        at_swap = len(got)
        assert ros.spin_until(lambda: len(got) >= len(want_a) + len(want_b), timeout=90), got
        ros.spin_until(lambda: False, timeout=1.0)  # a doubled verdict would have come by now
    finally:
        stop_processes(procs)
    trial_a, trial_b = want_a[0]["trial"], want_b[0]["trial"]
    got_a = [v for v in got if v["trial"] == trial_a]
    got_b = [v for v in got if v["trial"] == trial_b]
    assert len(got) == len(got_a) + len(got_b) == len(want_a) + len(want_b)
    assert at_swap < len(got_a), "the swap did not come during trial A"
    assert split(got_a) == split(want_a) and split(got_b) == split(want_b)
    old_id, new_id = (f"{x.path} sha256:{x.file_sha256}" for x in (bundle, new))
    assert {v["model"] for v in got_a} == {old_id} and {v["model"] for v in got_b} == {new_id}
    assert [m["state"] for m in models] == ["pending", "applied"], models
    for m in models:
        assert (m["old_sha256"], m["new_sha256"]) == (bundle.file_sha256, new.file_sha256)
    assert models[1]["trial"] == trial_b and trial_b in models[1]["message"]
    if nodes:
        monitor = next(n for n in nodes if n.get_name() == "failure_monitor")
        assert monitor.model == new_id and monitor.core.current is not bundle


def test_wrench_timeout_applied_at_run_time(ros, client):
    """A trial the segmenter would keep for an hour ends once ``wrench_timeout`` is set
    short; ``poll_period`` and the composer's ``publish_period`` apply too; ``wrench_qos``
    (read-only) and a timeout out of range are refused."""
    import json

    from geometry_msgs.msg import WrenchStamped
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from rcbht_monitor.nodes.behavior_composer import BehaviorComposer
    from rcbht_monitor.nodes.primitive_segmenter import PrimitiveSegmenter
    from rcbht_monitor.nodes.qos import reliable, wrench_qos

    seg = ros.add(PrimitiveSegmenter(context=ros.context, parameter_overrides=[
        Parameter("wrench_timeout", value=3600.0), Parameter("startup_hold", value=0.0)]))
    got: list[dict] = []
    client.create_subscription(String, TOPICS["primitives"],
                               lambda m: got.append(json.loads(m.data)), reliable())
    wrench = client.create_publisher(WrenchStamped, TOPICS["wrench"], wrench_qos("reliable", 100))
    state = client.create_publisher(String, TOPICS["state"], latched(10))
    assert ros.spin_until(lambda: wrench.get_subscription_count() == 1
                          and state.get_subscription_count() >= 2, timeout=10)
    state.publish(String(data="approach"))
    for k in range(40):
        msg = WrenchStamped()
        msg.header.stamp.nanosec = 5_000_000 * k
        msg.wrench.force.x = 0.1 * k
        wrench.publish(msg)
    ends = lambda: [m for m in got if m.get("checkpoint") == "end"]  # noqa: E731
    ros.spin_until(lambda: False, timeout=1.5)  # > the default timeout: still running
    assert not ends() and any(m["kind"] == "trial_start" for m in got)
    for name, value, reason in (("wrench_timeout", -1.0, "out of range"),
                                ("wrench_qos", "reliable", "read-only"),
                                ("wrench_timeout", 1, "Wrong parameter type")):
        [res] = set_remote(ros, client, "primitive_segmenter", **{name: value})
        assert not res.successful and reason in res.reason, res.reason
    results = set_remote(ros, client, "primitive_segmenter", wrench_timeout=0.2,
                         poll_period=0.002)
    assert all(r.successful for r in results), results
    assert ros.spin_until(ends, timeout=10)
    assert any(f.startswith("interrupted:wrench timeout") for f in ends()[0]["flags"])
    assert seg.timeout == 0.2
    if seg.poll_timer is not None:
        assert seg.poll_timer.timer_period_ns == 2_000_000
    comp = ros.add(BehaviorComposer(context=ros.context))
    assert comp.layer_timer is not None
    assert set_remote(ros, client, "behavior_composer", publish_period=0.0)[0].successful
    assert comp.layer_timer is None and comp.period == 0.0
    assert set_remote(ros, client, "behavior_composer", publish_period=0.6)[0].successful
    assert comp.layer_timer.timer_period_ns == pytest.approx(100_000_000, abs=1)
