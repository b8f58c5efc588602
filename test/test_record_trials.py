"""Recording your own trials, end to end on the synthetic press_fit_demo task: the wrench
player plays a session as the cell would run it, trial_recorder writes one bag per trial
and LABELS.csv (read back with mcap, message for message), the trials are labelled (live on
rcbht/label, and by hand in the CSV), calibrated (`rcbht calibrate`: the task file's copy with
thresholds from the recorded successes), trained on with `rcbht train`, predicted, and replayed
through the node graph with the verdicts of predict. Trained like the session's own bag
(ros2 bag record's layout, written by rosbags), they give the same verdicts.

The steps are module fixtures in order (record -> label -> calibrate -> train).
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import pytest

from rcbht_monitor import cli

pytest.importorskip("rclpy", reason="rclpy is not installed (pip install .[ros])")
pytest.importorskip("mcap_ros2.reader", reason="mcap-ros2-support is not installed")

from conftest import next_domain  # noqa: E402

pytestmark = pytest.mark.slow  # make test-fast leaves it to make test


TRIALS = 6  # in the played session (half successes)
BY_TOPIC = 4  # labelled live; the rest by hand in LABELS.csv


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("record") / "demo"
    assert cli.main(["demo-task", str(folder), "--trials", str(TRIALS)]) == 0
    return folder


def _truth(demo: Path) -> list[tuple[str, str]]:
    """(``bags/session-1#k``, outcome) of the played session, in order."""
    with (demo / "labels.csv").open(newline="") as fh:
        return [(r["trial"], r["outcome"]) for r in csv.DictReader(fh)
                if r["trial"].startswith("bags/session-1#")]


@pytest.fixture(scope="module")
def recorded(demo):
    """Play session-1 (rate 2) into a trial_recorder; label the first trials on rcbht/label
    as each ends (and try a second label: rejected on /diagnostics)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from rcbht_monitor.nodes.all_in_one import build
    from rcbht_monitor.nodes.qos import reliable
    from rcbht_monitor.nodes.spinning import teardown
    from rcbht_monitor.nodes.topics import TOPICS
    from rcbht_monitor.nodes.trial_recorder import LABEL_TOPIC, TrialRecorderNode

    out, task = demo / "recorded", str(demo / "task.yaml")
    truth = _truth(demo)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=next_domain())
    ex = SingleThreadedExecutor(context=ctx)
    statuses: list = []
    nodes = []
    try:
        recorder = TrialRecorderNode(context=ctx, parameter_overrides=[
            Parameter("output", value=str(out)), Parameter("task", value=task)])
        operator = rclpy.create_node("operator", context=ctx)
        label = operator.create_publisher(String, LABEL_TOPIC, reliable(10))
        operator.create_subscription(DiagnosticArray, TOPICS["diagnostics"],
                                     lambda a: statuses.extend(a.status), 100)
        nodes = [recorder, operator, *build(ctx, {"wrench_player": {
            "trial": str(demo / "bags" / "session-1"), "task": task, "rate": 2.0,
            "start_delay": 0.5}}, names=["wrench_player"])]
        for n in nodes:
            ex.add_node(n)
        labelled, end = [], time.monotonic() + 120
        while len(labelled) < TRIALS and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)
            last = recorder.core.last
            if last is not None and (not labelled or labelled[-1] is not last):
                labelled.append(last)
                if len(labelled) <= BY_TOPIC:
                    label.publish(String(data=truth[len(labelled) - 1][1]))
                if len(labelled) == 2:
                    label.publish(String(data="failure:twice"))  # a second label: rejected
        def count(name: str) -> int:
            return sum(s.name == name for s in statuses)

        end = time.monotonic() + 5
        while time.monotonic() < end and (count("rcbht: labels") < BY_TOPIC + 1
                                          or count("rcbht: recorder") < TRIALS):
            ex.spin_once(timeout_sec=0.02)
    finally:
        teardown(ex, nodes, ctx)
    assert len(labelled) == TRIALS
    return out, statuses


@pytest.fixture(scope="module")
def labelled(demo, recorded):
    """The rest labelled by hand in LABELS.csv, as an operator does."""
    out, _ = recorded
    truth = _truth(demo)
    with (out / "LABELS.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    for row, (_, outcome) in zip(rows[1 + BY_TOPIC:], truth[BY_TOPIC:]):
        row[1] = outcome
    with (out / "LABELS.csv").open("w", newline="") as fh:
        csv.writer(fh, lineterminator="\n").writerows(rows)
    return out / "LABELS.csv"


@pytest.fixture(scope="module")
def calibrated(demo, labelled) -> Path:
    """The task file's copy calibrated on the recorded successes: the task every later step
    takes (its thresholds, not the hand-set ones, segment the trials)."""
    from rcbht_monitor.taxonomy import load_config

    task = demo / "calibrated.yaml"
    assert cli.main(["calibrate", "--task", str(demo / "task.yaml"), "--labels", str(labelled),
                     "-o", str(task)]) == 0
    cfg, hand = load_config(None, task), load_config(None, demo / "task.yaml")
    assert cfg.profile.name == "calibrated" and task.with_suffix(".png").is_file()
    assert cfg.profile.thresholds != hand.profile.thresholds
    return task


@pytest.fixture(scope="module")
def trained(calibrated, labelled):
    model = calibrated.with_name("recorded.npz")
    assert cli.main(["train", "--task", str(calibrated), "--labels", str(labelled),
                     "-o", str(model), "--no-search", "--quiet"]) == 0
    return model


def _predict(capsys, argv: list[str]) -> list[dict]:
    capsys.readouterr()
    assert cli.main(["predict", "--json", *argv]) == 0
    return [json.loads(line) for line in capsys.readouterr().out.splitlines()]


def _bags(out: Path) -> list[Path]:
    return sorted(p for p in out.iterdir() if p.is_dir())


def test_every_trial_is_a_bag_as_played_message_for_message(demo, recorded):
    from mcap_ros2.reader import read_ros2_messages

    from benchmarks.record import Published, read_bag

    out, _ = recorded
    played: list[Published] = [Published()]  # session-1 read with mcap, split at its ends
    for m in read_ros2_messages(str(next((demo / "bags" / "session-1").glob("*.mcap")))):
        if m.schema.name == "std_msgs/msg/String":
            played[-1].states.append(m.ros_msg.data)
            if m.ros_msg.data == "Done":
                played.append(Published())
            continue
        st, f, t = m.ros_msg.header.stamp, m.ros_msg.wrench.force, m.ros_msg.wrench.torque
        played[-1].stamps.append(st.sec * 10**9 + st.nanosec)
        played[-1].values.append((f.x, f.y, f.z, t.x, t.y, t.z))
    bags = _bags(out)
    assert len(bags) == TRIALS == len(played) - 1
    for bag, want in zip(bags, played):
        got = read_bag(bag)
        assert (bag / "metadata.yaml").is_file() and (bag / f"{bag.name}_0.mcap").is_file()
        assert got.values == want.values and got.states == want.states
        # the player stamps from its clock: the same spacing, every sample
        assert [s - got.stamps[0] for s in got.stamps] == \
            [s - want.stamps[0] for s in want.stamps]


def test_labels_from_the_topic_are_in_the_csv_and_a_second_one_is_rejected(demo, recorded):
    out, statuses = recorded
    with (out / "LABELS.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["trial"] for r in rows] == [b.name for b in _bags(out)]
    assert [r["outcome"] for r in rows] == [o for _, o in _truth(demo)[:BY_TOPIC]] + \
        [""] * (TRIALS - BY_TOPIC)
    assert all(r["note"] == "" for r in rows)  # every trial ended by its end state
    labels = [s for s in statuses if s.name == "rcbht: labels"]
    rejected = [s for s in labels if s.level == s.WARN]
    assert len(rejected) == 1 and "labelled" in rejected[0].message
    assert {kv.key: kv.value for kv in rejected[0].values}["reason"] == "twice"
    assert sum(s.name == "rcbht: recorder" for s in statuses) == TRIALS


def test_trained_on_the_recording_replays_as_predicted(demo, calibrated, trained, capsys):
    from rcbht_monitor.nodes.replay import replay

    task, bags = str(calibrated), [str(b) for b in _bags(demo / "recorded")]
    want = [(v["trial"], v["checkpoint"], v["verdict"], v["p_failure"]) for v in _predict(
        capsys, [*bags, "--task", task, "--model", str(trained)])]
    assert {v[1] for v in want} >= {"Reach", "PressFit", "end"}
    got = [(v["trial"], v["checkpoint"], v["verdict"], v["p_failure"])
           for v in replay(bags, str(trained), rate=2.0, domain=next_domain(), task=task)]
    assert sorted(got) == sorted(want)


def test_the_recording_trains_as_ros2_bag_record_of_the_session(demo, calibrated, labelled,
                                                                 trained, capsys):
    task = str(calibrated)
    model = demo / "session.npz"
    session = demo / "session-1-labels.csv"
    session.write_text("trial,outcome\n" + "".join(f"{t},{o}\n" for t, o in _truth(demo)))
    assert cli.main(["train", "--task", task, "--labels", str(session), "-o", str(model),
                     "--no-search", "--quiet"]) == 0
    for inputs in (["--labels", str(labelled)], [str(demo / "bags" / "session-1")]):
        a, b = (_predict(capsys, [*inputs, "--task", task, "--model", str(m)])
                for m in (trained, model))
        assert [(v["checkpoint"], v["verdict"], v["p_failure"]) for v in a] == \
            [(v["checkpoint"], v["verdict"], v["p_failure"]) for v in b]
