"""``python -m rcbht_monitor.nodes.demo``: the graph is warmed up before the first trial, and the
warm-up trial's verdicts are not printed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT, next_domain

WARM_ID = "WARMUP_SUCCESS/warm-up"


def _v(trial: str, checkpoint: str = "end") -> dict:
    return {"trial": trial, "checkpoint": checkpoint, "verdict": "success", "p_failure": 0.1,
            "failure_class": None, "latency_ms": 3.0}


def test_warm_up_verdicts_and_alarm_flags_are_not_printed():
    from rcbht_monitor.nodes.demo import WARM_UP, Verdicts

    assert "/".join(WARM_UP) == WARM_ID
    lines: list[str] = []
    seen = Verdicts(WARM_ID, lines.append)
    seen.alarm(False)
    seen.verdict(_v(WARM_ID, "approach"))
    seen.verdict(_v(WARM_ID, "alarm"))
    seen.verdict(_v(WARM_ID))
    assert lines == [] and seen.count(seen.warm) == 2 and seen.got == []
    seen.printing = True
    seen.alarm(False)
    seen.verdict(_v("D/T"))
    assert lines[0] == "alarm    rcbht/failure_alarm = False"
    assert lines[1].startswith("verdict  D/T ") and lines[1].endswith("(3.0 ms)")
    assert seen.count(seen.got) == 1


def test_without_warm_up_everything_is_printed():
    from rcbht_monitor.nodes.demo import Verdicts

    lines: list[str] = []
    seen = Verdicts(None, lines.append)
    seen.alarm(True)
    seen.verdict(_v(WARM_ID))
    assert len(lines) == 2


@pytest.mark.ros
def test_demo_warms_up_then_prints_only_the_trials(tmp_path):
    """Without the dev data (``--shared`` elsewhere) the demo replays two synthetic trials:
    7 checkpoint verdicts (and any anytime alarm), all printed after the warm-up line, none
    of the warm-up trial."""
    pytest.importorskip("rclpy", reason="rclpy is not installed (pip install .[ros])")
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    res = subprocess.run([sys.executable, "-m", "rcbht_monitor.nodes.demo", "--shared",
                          str(tmp_path)], env=env, capture_output=True, text=True, timeout=240)
    lines = res.stdout.splitlines()
    assert res.returncode == 0, res.stdout + res.stderr
    warmed = next((k for k, line in enumerate(lines) if line.startswith("graph warmed up")),
                  None)
    assert warmed is not None, res.stdout
    printed = [k for k, line in enumerate(lines) if line.startswith("verdict ")]
    verdicts = [k for k in printed if lines[k].split()[2] != "alarm"]  # not anytime alarms
    assert len(verdicts) == 7 and min(printed) > warmed
    assert not [line for line in lines if WARM_ID in line]
    assert "7 of 7 verdicts received" in lines[-1]


def test_demo_runs_the_lowest_latency_layout_by_default(tmp_path):
    """The segmenter, the composer and the monitor share one rcbht_container process unless
    --separate."""
    from rcbht_monitor.nodes.demo import NODES, commands

    default = commands(tmp_path, "p.yaml")
    names = [Path(c[0]).name for c in default]
    assert names == ["anytime_composer", "rcbht_container"]
    assert default[-1][1:4] == ["primitive_segmenter", "behavior_composer", "failure_monitor"]
    assert all(c[-2:] == ["--params-file", "p.yaml"] for c in default)
    assert [Path(c[0]).name for c in commands(tmp_path, "p.yaml", separate=True)] == list(NODES)
