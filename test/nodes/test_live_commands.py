"""`rcbht label` and `rcbht set-model` against real nodes over DDS (a private domain; the
nodes spun in a thread of the test, the command in its main thread): a label taken or
rejected with the recorder's reason, a model taken or refused with the monitor's; their
error paths (no recorder, no monitor, a bad label, a missing file); the CLI without rclpy."""

from __future__ import annotations

import re
import subprocess
import sys
import threading
import time
from contextlib import contextmanager

import pytest

from rcbht_monitor import cli

pytest.importorskip("rclpy", reason="rclpy is not installed (pip install .[ros])")


@pytest.fixture
def domain(monkeypatch, ros):
    """The commands on the test's private domain."""
    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros.domain_id))
    return ros.domain_id


@contextmanager
def spinning(ros):
    """The test's nodes spun in a thread while the body runs."""
    stop = threading.Event()
    thread = threading.Thread(target=lambda: ros.spin_until(stop.is_set, timeout=300))
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def test_the_cli_without_rclpy():
    code = ("import sys; sys.modules['rclpy'] = None\n"  # import rclpy -> ImportError
            "from rcbht_monitor import cli\n"
            "assert cli.main(['label', 'succes']) == 2\n"
            "assert cli.main(['set-model', 'missing.npz']) == 2\n"
            "cli.main(['--help'])\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert all(re.search(rf"^\s+{c}\s", done.stdout, re.M) for c in ("label", "set-model", "watch"))
    assert "'succes' is not success, failure or failure:<class>" in done.stderr
    assert "model bundle not found:" in done.stderr and "missing.npz" in done.stderr


@pytest.mark.parametrize("argv, why", [
    (["label", "succes"], "'succes' is not success, failure or failure:<class>"),
    (["label", "failure:"], "an empty failure class"),
    (["label", "success:x"], "a failure class is for failures only"),
    (["label", "success@trial-1", "--trial", "trial-2"], "names its trial already"),
    (["set-model", "no-such.npz"], "model bundle not found:"),
])
def test_bad_input_is_refused_before_any_node(capsys, argv, why):
    assert cli.main(argv) == 2
    assert why in capsys.readouterr().err


def test_no_recorder_and_no_monitor_on_the_domain(capsys, domain, tmp_path):
    assert cli.main(["label", "success", "--timeout", "1"]) == 1
    err = capsys.readouterr().err
    assert f"no trial recorder subscribes to /rcbht/label on ROS domain {domain}" in err
    assert "nothing sent" in err
    assert cli.main(["set-model", "default", "--timeout", "1"]) == 1
    assert f"no node 'failure_monitor' answers its parameter services on ROS domain {domain}" \
        in capsys.readouterr().err


def _one_trial(core) -> None:
    """A short hiro_snap trial (approach, 50 samples, end) into the recorder's core."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from rcbht_monitor.io.recording import STATE, WRENCH

    t0 = time.time_ns()
    core.take(STATE, t0, serialize_message(String(data="approach")), "approach")
    for k in range(50):
        w = WrenchStamped()
        w.header.stamp.sec, w.header.stamp.nanosec = divmod(t0 + (k + 1) * 5_000_000, 10**9)
        w.wrench.force.z = float(k)
        core.take(WRENCH, t0 + (k + 1) * 5_000_000, serialize_message(w))
    core.take(STATE, t0 + 300_000_000, serialize_message(String(data="end")), "end")


def test_a_label_taken_and_rejected_by_the_recorder(ros, domain, tmp_path, capsys):
    from rclpy.parameter import Parameter

    from rcbht_monitor.io.labels import read_labels
    from rcbht_monitor.nodes.trial_recorder import TrialRecorderNode

    recorder = ros.add(TrialRecorderNode(context=ros.context, parameter_overrides=[
        Parameter("output", value=str(tmp_path / "trials"))]))
    with spinning(ros):
        assert cli.main(["label", "success"]) == 1
        assert "/trial_recorder: rejected: label 'success': no trial has ended yet" in \
            capsys.readouterr().err
    _one_trial(recorder.core)  # the node's tick records it (after the reorder window)
    with spinning(ros):
        deadline = time.monotonic() + 30
        while not recorder.core.written and time.monotonic() < deadline:
            time.sleep(0.05)
        (name,) = recorder.core.written
        assert cli.main(["label", "failure:jammed"]) == 0
        assert capsys.readouterr().out == f"/trial_recorder: {name} labelled failure:jammed\n"
        assert cli.main(["label", "success", "--trial", name]) == 1  # once
        assert f"{name} is labelled 'failure:jammed' already" in capsys.readouterr().err
        assert cli.main(["label", "success", "--trial", "trial-0"]) == 1
        assert "this recorder wrote no trial 'trial-0'" in capsys.readouterr().err
    (row,) = read_labels(tmp_path / "trials" / "LABELS.csv").rows
    assert (row.text, row.outcome, row.failure_class) == (name, "failure", "jammed")


def test_a_model_taken_and_refused_by_the_monitor(ros, domain, tmp_path, capsys):
    from rcbht_monitor.nodes.failure_monitor import FailureMonitor

    monitor = ros.add(FailureMonitor(context=ros.context))  # the shipped bundle
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"not a bundle")
    with spinning(ros):
        assert cli.main(["set-model", str(corrupt)]) == 1
        err = capsys.readouterr().err
        assert err.startswith("failure_monitor: refused: model not changed:") and \
            str(corrupt) in err
        assert monitor.get_parameter("model").value == ""  # the old one stays
        assert monitor.core.pending is None
        assert cli.main(["set-model", "default"]) == 0
        assert "failure_monitor: model (the shipped bundle) taken" in capsys.readouterr().out
        assert monitor.core.pending is not None  # a swap requested, for the next trial
        assert cli.main(["set-model", "default", "--node", "/ns/failure_monitor",
                         "--timeout", "1"]) == 1
        assert "no node '/ns/failure_monitor' answers" in capsys.readouterr().err


def test_a_cell_in_a_namespace(ros, domain, tmp_path, capsys):
    """A recorder and a monitor in namespace ``cell1`` (launch namespace:=cell1): found and
    answered with --namespace cell1, not on the root namespace."""
    from rclpy.parameter import Parameter

    from rcbht_monitor.nodes.failure_monitor import FailureMonitor
    from rcbht_monitor.nodes.trial_recorder import TrialRecorderNode

    ros.add(TrialRecorderNode(context=ros.context, namespace="cell1", parameter_overrides=[
        Parameter("output", value=str(tmp_path / "trials"))]))
    ros.add(FailureMonitor(context=ros.context, namespace="cell1"))
    with spinning(ros):
        assert cli.main(["label", "success", "--timeout", "1"]) == 1
        assert "no trial recorder subscribes to /rcbht/label" in capsys.readouterr().err
        assert cli.main(["label", "success", "--namespace", "cell1"]) == 1
        assert "/cell1/trial_recorder: rejected: label 'success': no trial has ended yet" in \
            capsys.readouterr().err
        assert cli.main(["set-model", "default", "--namespace", "cell1"]) == 0
        assert "/cell1/failure_monitor: model (the shipped bundle) taken" in \
            capsys.readouterr().out
    assert cli.main(["watch", "--namespace", "cell1/"]) == 2
    assert "--namespace 'cell1/' is not a ROS namespace" in capsys.readouterr().err
