"""The README's "Your own task" walkthrough on the synthetic press_fit_demo task (three
states named otherwise, a 1 kHz sensor, ten times HIRO's forces): bags and labels written,
trained, predicted offline, refused for another task's bundle, and replayed through the node
graph over DDS with the verdicts of predict."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rcbht_monitor import cli

from conftest import next_domain

pytestmark = pytest.mark.slow  # make test-fast leaves it to make test


STATES = ["Reach", "PressFit", "Release"]


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("own_task") / "demo"
    assert cli.main(["demo-task", str(folder), "--trials", "6"]) == 0
    task, labels = folder / "task.yaml", folder / "labels.csv"
    assert cli.main(["train", "--task", str(task), "--labels", str(labels), "-o",
                     str(folder / "model.npz"), "--no-search", "--quiet"]) == 0
    return folder


def _predict(capsys, argv: list[str]) -> list[dict]:
    capsys.readouterr()
    assert cli.main(["predict", "--json", *argv]) == 0
    return [json.loads(line) for line in capsys.readouterr().out.splitlines()]


def test_labels_template_lists_every_trial_of_both_sessions(demo, tmp_path):
    out = tmp_path / "labels.csv"
    assert cli.main(["labels", str(demo / "bags"), "--task", str(demo / "task.yaml"),
                     "-o", str(out)]) == 0
    rows = out.read_text().splitlines()
    assert rows[0] == "trial,outcome,failure_class" and len(rows) == 1 + 12
    assert all(r.endswith(",,") for r in rows[1:])  # outcomes left to fill in
    assert cli.main(["labels", str(demo / "bags"), "-o", str(out)]) == 2  # never overwritten


def test_trained_on_the_task_predicts_its_checkpoints(demo, capsys):
    bundle = demo / "model.npz"
    got = _predict(capsys, [str(demo / "bags"), "--task", str(demo / "task.yaml"),
                            "--model", str(bundle)])
    truth = {r.split(",")[0]: r.split(",")[1] for r in
             (demo / "labels.csv").read_text().splitlines()[1:]}
    ends = {v["trial"]: v["verdict"] for v in got if v["checkpoint"] == "end"}
    assert len(ends) == 12 and {v["checkpoint"] for v in got} <= {*STATES, "end", "alarm"}
    assert sum(ends[t] == truth[t] for t in ends) >= 11  # trained on them: (nearly) all right


def test_a_bundle_of_another_task_is_refused(demo, capsys):
    capsys.readouterr()
    assert cli.main(["predict", str(demo / "bags"), "--task", str(demo / "task.yaml")]) == 2
    err = capsys.readouterr().err
    assert "trained for task 'hiro_snap'" in err and "states:" in err


def test_replayed_through_the_node_graph_as_predicted(demo, capsys):
    pytest.importorskip("rclpy")
    from rcbht_monitor.nodes.replay import replay

    bag, task, model = demo / "bags" / "session-2", demo / "task.yaml", demo / "model.npz"
    want = [(v["trial"], v["checkpoint"], v["verdict"], v["p_failure"]) for v in _predict(
        capsys, [str(bag), "--task", str(task), "--model", str(model)])]
    got = [(v["trial"], v["checkpoint"], v["verdict"], v["p_failure"])
           for v in replay([str(bag)], str(model), rate=2.0, domain=next_domain(),
                           task=str(task))]
    assert sorted(got) == sorted(want)
