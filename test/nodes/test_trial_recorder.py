"""trial_recorder over real DDS, as a process of its own: a 1 kHz stream recorded without a
lost sample (benchmarks/record.py, short), and a stop mid-trial (SIGINT, SIGTERM) that leaves
the trial's bag closed, readable and marked incomplete. Every bag is read back with mcap."""

from __future__ import annotations

import csv
import signal
import time

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed (pip install .[ros])")
pytest.importorskip("mcap_ros2.reader", reason="mcap-ros2-support is not installed")

from benchmarks.record import Publisher, read_bag, run, spawn_recorder  # noqa: E402
from rcbht_monitor.nodes.processes import stop_processes  # noqa: E402

from conftest import next_domain  # noqa: E402


def test_a_1khz_stream_is_recorded_without_a_lost_sample(tmp_path):
    lines: list[str] = []
    result = run(20.0, tmp_path / "trials", next_domain(), 1000.0, report=lines.append)
    assert result.published > 15_000, lines
    assert result.ok, "\n".join(lines)
    assert result.recorded == result.published and len(result.lines) >= 2


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_mid_trial_closes_its_bag_marked_incomplete(ros, tmp_path, sig):
    out = tmp_path / "trials"
    proc = spawn_recorder(out, ros.domain_id)
    pub = Publisher(ros.context)
    try:
        assert pub.wait_for_recorder(), proc.stdout
        time.sleep(1.0)
        pub.start(8.0)  # into the first (10 s) trial
        while len(pub.trials) < 1 or len(pub.trials[0].stamps) < 3000:
            time.sleep(0.05)
        proc.send_signal(sig)
        output, _ = proc.communicate(timeout=10)
    finally:
        pub.close()
        stop_processes([proc])
    assert proc.returncode == 0, output
    (bag,) = [b for b in out.iterdir() if b.is_dir()]
    got, sent = read_bag(bag), pub.trials[0]
    n = len(got.stamps)
    assert 3000 <= n < len(sent.stamps)
    assert got.stamps == sent.stamps[:n] and got.values == sent.values[:n]
    assert got.states == sent.states[:len(got.states)] and got.states[0] == "Reach"
    with (out / "LABELS.csv").open(newline="") as fh:
        (row,) = csv.DictReader(fh)
    assert row["trial"] == bag.name and row["outcome"] == ""
    assert row["note"].startswith("incomplete: the recorder stopped during")


def test_rcbht_record_runs_the_node_until_ctrl_c(ros, tmp_path):
    import os
    import subprocess
    import sys

    from benchmarks.record import ROOT, TASK

    out = tmp_path / "trials"
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros.domain_id), PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "rcbht_monitor.cli", "record", str(out),
                             "--task", str(TASK)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    pub = Publisher(ros.context)
    try:
        assert pub.wait_for_recorder()
        proc.send_signal(signal.SIGINT)
        output, _ = proc.communicate(timeout=10)
    finally:
        pub.close()
        stop_processes([proc])
    assert proc.returncode == 0, output
    assert "recording task 'press_fit_demo' (ft/wrench, cell/state) into" in output
    assert out.is_dir() and not any(out.iterdir())  # no trial, no bag, no LABELS.csv
