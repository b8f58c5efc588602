"""Hostile messages over real DDS on every topic the nodes subscribe to (issue 20): a fuzz
suite of generated messages, spoofed summaries, replays, a second writer, a flapping state
topic. Every node stays up, counts what it rejected, and the next well-formed trial gets
exactly `rcbht predict`'s verdicts, complete."""

from __future__ import annotations

import json
import math

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed (pip install .[ros])")

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_nodes import GRAPH_READY, expected, listen  # noqa: E402

from benchmarks.ros_graph import split  # noqa: E402
from rcbht_monitor.io.trials import load_trial  # noqa: E402
from rcbht_monitor.nodes.all_in_one import build  # noqa: E402
from rcbht_monitor.nodes.processes import ready_counts, wait_for_graph  # noqa: E402
from rcbht_monitor.nodes.qos import latched, reliable  # noqa: E402
from rcbht_monitor.nodes.topics import TOPICS  # noqa: E402
from rcbht_monitor.nodes.wrench_player import WrenchPlayer  # noqa: E402
from rcbht_monitor.online.composer import ComposerCore  # noqa: E402
from rcbht_monitor.online.segmenter import segmenter_messages  # noqa: E402

from helpers.chain import SIM_F, SIM_S  # noqa: E402

JSON_TOPICS = ("primitives", "runs", "summary", "prefix")
NODES = ("primitive_segmenter", "behavior_composer", "anytime_composer", "failure_monitor")


def _real_messages(bundle, trial) -> dict[str, list[dict]]:
    """A trial's messages on each JSON topic (to replay and mutate): they belong to runs the
    graph under test never announced; the announcements are of another pass (an attacker
    who announces the runs of the summaries it forges is beyond what the graph can tell:
    SROS2, docs/reliability.md)."""
    comp = ComposerCore(bundle.config)
    out: dict[str, list[dict]] = {t: [] for t in JSON_TOPICS}
    out["runs"] = [m for m in segmenter_messages(trial, bundle.config)
                   if m["kind"] == "trial_start"]
    for m in segmenter_messages(trial, bundle.config, eval_period=0.1):
        out["primitives"].append(m)
        if m["kind"] == "trial_start":
            comp.primitive(m)
        elif m["kind"] == "checkpoint":
            out["summary"].append(json.loads(json.dumps(comp.checkpoint(m))))
        elif m["kind"] == "prefix":
            out["prefix"].append(json.loads(json.dumps(comp.prefix(m))))
        else:
            comp.primitive(m)
    return out


_SCALAR = st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=20))
_JSON = st.recursive(_SCALAR, lambda kids: st.one_of(
    st.lists(kids, max_size=5), st.dictionaries(st.text(max_size=8), kids, max_size=5)),
    max_leaves=20)
_TEXT = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=200)


def _hostile_text(real: list[dict]):
    """Strings for a JSON topic: garbage, JSON of any shape, deep nesting, huge numbers,
    huge strings, real messages with one field replaced, real messages replayed."""
    mutated = st.builds(lambda m, key, val: json.dumps({**m, key: val}, allow_nan=True),
                        st.sampled_from(real), st.sampled_from(sorted({k for m in real
                                                                        for k in m})), _JSON)
    return st.one_of(
        _TEXT, _JSON.map(lambda d: json.dumps(d, allow_nan=True)),
        st.integers(10, 3000).map(lambda n: "[" * n + "]" * n),
        st.integers(10, 3000).map(lambda n: '{"a":' * n + "1" + "}" * n),
        st.integers(50, 100_000).map(lambda n: '{"schema": 1' + "0" * n + "}"),
        st.integers(300_000, 1_000_000).map(lambda n: '"' + "x" * n + '"'),
        mutated, st.sampled_from(real).map(json.dumps))


def _hostile(real: dict[str, list[dict]]):
    state = st.one_of(_TEXT, st.sampled_from(["approach", "end", "", "; ", "x" * 1_000_000,
                                              "mating; samples-lost:9", "idle"]))
    trial = st.one_of(_TEXT, st.sampled_from(["", "   ", "t" * 100_000]))
    value = st.one_of(st.floats(-50, 50), st.sampled_from([math.nan, math.inf, 1e30]))
    wrench = st.tuples(st.integers(0, 2**31), st.lists(value, min_size=6, max_size=6))
    return st.lists(st.one_of(
        *[st.tuples(st.just(t), _hostile_text(real[t])) for t in JSON_TOPICS],
        st.tuples(st.just("state"), state), st.tuples(st.just("trial"), trial),
        st.tuples(st.just("wrench"), wrench)), min_size=1, max_size=12)


class _Attacker:
    """A process on the domain publishing on every topic the nodes read (a second writer
    on each)."""

    def __init__(self, ros) -> None:
        self.node = ros.add(rclpy.create_node("attacker", context=ros.context))
        qos = {"runs": latched(10), "summary": latched(20), "primitives": reliable(),
               "prefix": reliable(), "state": latched(10), "trial": latched(1)}
        self.pubs = {k: self.node.create_publisher(String, TOPICS[k], q)
                     for k, q in qos.items()}
        self.pubs["wrench"] = self.node.create_publisher(WrenchStamped, TOPICS["wrench"],
                                                         reliable(1000))

    def send(self, topic: str, payload) -> None:
        if topic != "wrench":
            self.pubs[topic].publish(String(data=payload))
            return
        msg = WrenchStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(payload[0], 10**9)
        f, m = msg.wrench.force, msg.wrench.torque
        f.x, f.y, f.z, m.x, m.y, m.z = payload[1]
        self.pubs["wrench"].publish(msg)


def _graph(ros):
    nodes = {n.get_name(): n for n in build(ros.context, with_player=False)}
    ros.add(*nodes.values())
    probe = ros.add(rclpy.create_node("hostile_probe", context=ros.context))
    # one process: the composers take the segmenter's messages directly, not from the topic
    # (a forged primitive reaches no composer; the fuzz still hits every other input)
    ready = ready_counts(list(nodes), GRAPH_READY)
    assert wait_for_graph(probe, timeout=30, ready=ready) is not None
    statuses: list[DiagnosticStatus] = []
    probe.create_subscription(DiagnosticArray, TOPICS["diagnostics"],
                              lambda a: statuses.extend(a.status), 100)
    return nodes, statuses


def _play(ros, folders, got, n_want, **params) -> None:
    player = ros.add(WrenchPlayer(context=ros.context, parameter_overrides=[
        rclpy.parameter.Parameter(k, value=v) for k, v in
        {"trial": ":".join(map(str, folders)), "rate": 5.0, "start_delay": 0.5,
         **params}.items()]))
    assert ros.spin_until(lambda: len(got) >= n_want, timeout=90), (len(got), n_want)
    player.close()


_DDS_FUZZ = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                     suppress_health_check=list(HealthCheck))


@pytest.mark.ros
def test_fuzz_every_topic_then_next_trial_exact(ros, data_dir, bundle):
    """Generated hostile messages on every topic every node subscribes to: no node dies,
    every node's rejection counters rise (and its ``rcbht: inputs`` status says WARN), no
    verdict names a trial that never ran; then a well-formed trial gets exactly `rcbht
    predict`'s verdicts and alarm, complete."""
    nodes, statuses = _graph(ros)
    got, alarms = listen(ros)
    attacker = _Attacker(ros)
    real = _real_messages(bundle, load_trial(data_dir / SIM_F))

    @_DDS_FUZZ
    @given(_hostile(real))
    def attack(msgs):
        for topic, payload in msgs:
            attacker.send(topic, payload)
        ros.spin_until(lambda: False, timeout=0.05)

    attack()
    ros.spin_until(lambda: False, timeout=1.5)  # the last fragment times out
    for name in NODES:
        assert nodes[name].checks.stats.total > 0, (name, nodes[name].checks.stats.counts)
    assert ros.spin_until(lambda: {st.hardware_id.rsplit("/", 1)[-1] for st in statuses
                                   if st.name == "rcbht: inputs"
                                   and st.level == DiagnosticStatus.WARN} >= set(NODES), 10)
    spoofed = {m["trial"] for msgs in real.values() for m in msgs}
    assert not spoofed & {v["trial"] for v in got}
    ros.executor.remove_node(attacker.node)
    attacker.node.destroy_node()
    folder = data_dir / SIM_S
    want = expected(bundle, [folder])
    before = len(got)
    _play(ros, [folder], got, before + len(want))
    nxt = got[before:]
    assert split(nxt) == split(want), nxt
    assert all(v["complete"] for v in nxt), [(v["checkpoint"], v["flags"]) for v in nxt]


@pytest.mark.ros
def test_spoofed_summary_and_second_writer_over_dds(ros, data_dir, bundle):
    """A well-formed failure summary of a trial that never ran: no verdict, the alarm stays
    false. A second writer on ``wrench`` during a trial: that trial is flagged
    ``second-writer`` (WARN), its samples are not encoded; once it left, the next trial is
    exact and complete (no samples-lost)."""
    nodes, _ = _graph(ros)
    got, alarms = listen(ros)
    attacker = _Attacker(ros)
    fake = _real_messages(bundle, load_trial(data_dir / SIM_F))["summary"][-1]
    fake.update(trial="never-ran", run="feedbeef-1-00000000")
    for _ in range(3):
        attacker.send("summary", json.dumps(fake))
    ros.spin_until(lambda: False, timeout=1.0)
    assert not got and True not in alarms
    first, second = data_dir / SIM_F, data_dir / SIM_S
    want = expected(bundle, [second])
    player = ros.add(WrenchPlayer(context=ros.context, parameter_overrides=[
        rclpy.parameter.Parameter(k, value=v) for k, v in
        {"trial": f"{first}:{second}", "rate": 5.0, "start_delay": 0.5}.items()]))
    assert ros.spin_until(lambda: got, timeout=60)  # the first trial's approach verdict
    for k in range(300):
        attacker.send("wrench", (k * 5_000_000, [1.0] * 6))
    ros.executor.remove_node(attacker.node)
    attacker.node.destroy_node()
    n_states = sum(v["checkpoint"] != "alarm" for v in expected(bundle, [first, second]))
    assert ros.spin_until(lambda: sum(v["checkpoint"] != "alarm" for v in got) >= n_states,
                          timeout=90)
    ros.spin_until(lambda: False, timeout=0.5)
    player.close()
    mine = [v for v in got if v["trial"] == load_trial(first).id and v["checkpoint"] != "alarm"]
    assert any("second-writer:wrench" in v["flags"] and not v["complete"] for v in mine), mine
    assert nodes["primitive_segmenter"].core.second_writer["wrench"] > 0
    nxt = [v for v in got if v["trial"] == load_trial(second).id]
    assert split(nxt) == split(want) and all(v["complete"] for v in nxt), nxt
    assert "never-ran" not in {v["trial"] for v in got}
