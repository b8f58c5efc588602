"""docs/first-day.md, "Live: the first day in the cell", run as written over real DDS on a
private ROS domain: each terminal's command a process; the demo's bags/session-2 played into the
monitor (day-1 bundle) and the recorder; each trial labelled with `rcbht label` as it ends
(the outcome from demo/labels.csv); retrained on the recorded LABELS.csv; swapped in with
`rcbht set-model` (taken; the shipped bundle refused, exit 1); the next trial's verdicts named
by the new bundle."""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT, next_domain

pytest.importorskip("rclpy", reason="rclpy is not installed (pip install .[ros])")
pytestmark = pytest.mark.slow  # make test-fast leaves it to make test

DOC = ROOT / "docs" / "first-day.md"
SECTION = "## Live: the first day in the cell"


def _blocks(text: str) -> list[list[str]]:
    """The indented code blocks of ``text``, as lists of lines."""
    blocks, current = [], None
    for line in text.splitlines():
        if line.startswith("    "):
            if current is None:
                current = []
                blocks.append(current)
            current.append(line[4:])
        elif line.strip():
            current = None
    return blocks


def _doc() -> tuple[list[str], list[tuple[str | None, str]]]:
    """The walkthrough's offline commands (the first block) and the live section's
    ``(terminal, command)`` in order (``.venv/bin/`` ones: the ros2 block is for ROS
    machines)."""
    text = DOC.read_text()
    offline = _blocks(text)[0]
    live = text[text.index(SECTION):]
    live = live[:live.index("\n## ", len(SECTION))]
    steps, terminal = [], None
    for block in _blocks(live):
        for line in block:
            m = re.match(r"# terminal (\d+)", line)
            if m:
                terminal = m.group(1)
            elif line.startswith(".venv/bin/"):
                steps.append((terminal, re.sub(r"\s+#.*$", "", line)))  # its comment off
        terminal = None
    return offline, steps


def test_the_doc_names_every_step():
    offline, steps = _doc()
    assert any("rcbht train" in c for c in offline)
    names = [c.split()[0].removeprefix(".venv/bin/") + " " + c.split()[1] for _, c in steps]
    assert names == ["rcbht_all_in_one --ros-args", "rcbht record", "rcbht watch",
                     "wrench_player --ros-args", "rcbht label", "rcbht label", "rcbht train",
                     "rcbht set-model", "rcbht set-model", "wrench_player --ros-args"]
    assert [t for t, _ in steps] == ["1", "2", "3", "4", "5", "5", None, None, None, "4"]


class Shell:
    """The doc's commands run by bash in ``cwd`` (holding ``.venv``, as the repository root
    does), on one ROS domain."""

    def __init__(self, cwd: Path, domain: int) -> None:
        self.cwd = cwd
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        self.procs: list[subprocess.Popen] = []

    def run(self, command: str, timeout: float = 300) -> subprocess.CompletedProcess:
        return subprocess.run(["bash", "-c", command], cwd=self.cwd, env=self.env,
                              capture_output=True, text=True, timeout=timeout)

    def start(self, command: str, log: str) -> subprocess.Popen:
        """A terminal: ``exec`` so that the signal reaches the command itself."""
        with open(self.cwd / log, "w") as out:
            p = subprocess.Popen(["bash", "-c", f"exec {command}"], cwd=self.cwd, env=self.env,
                                 stdout=out, stderr=subprocess.STDOUT, text=True)
        self.procs.append(p)
        return p

    def log(self, name: str) -> str:
        return (self.cwd / name).read_text()


def _wait(pred, timeout: float, what: str, procs=()) -> None:
    end = time.monotonic() + timeout
    while not pred():
        dead = [p.args for p in procs if p.poll() is not None]
        assert not dead, f"exited while waiting for {what}: {dead}"
        assert time.monotonic() < end, f"not within {timeout} s: {what}"
        time.sleep(0.1)


def _rows(csv_path: Path) -> list[dict]:
    if not csv_path.exists():
        return []
    with csv_path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _ready(env: dict) -> bool:
    """Every node of terminals 1-3 subscribes to its inputs (seen from a probe process): the
    task's topics (segmenter and recorder), the recorder's labels, the monitor's and the
    watcher's topics."""
    from rcbht_monitor.nodes.topics import TOPICS

    want = {"/ft/wrench": 2, "/cell/state": 3, "/rcbht/label": 1,
            **{"/" + TOPICS[k]: 1 for k in ("verdict", "summary", "prefix")}}
    probe = ("import rclpy, sys, time\n"
             "from rclpy.context import Context\n"
             "ctx = Context(); rclpy.init(context=ctx)\n"
             "n = rclpy.create_node('probe', context=ctx)\n"
             "end = time.monotonic() + 60\n"
             "while time.monotonic() < end:\n"
             f"    if all(n.count_subscribers(t) >= k for t, k in {want!r}.items()):\n"
             "        sys.exit(0)\n"
             "    time.sleep(0.1)\n"
             "sys.exit(1)\n")
    return subprocess.run([sys.executable, "-c", probe], env=env, timeout=90).returncode == 0


def test_the_live_walkthrough_as_written(tmp_path):
    offline, steps = _doc()
    (tmp_path / ".venv").symlink_to(Path(sys.executable).parents[1])
    sh = Shell(tmp_path, next_domain())
    for command in offline:
        done = sh.run(command)
        assert done.returncode == 0, (command, done.stderr[-2000:])
    with (tmp_path / "demo" / "labels.csv").open(newline="") as fh:
        truth = [r["outcome"] for r in csv.DictReader(fh)
                 if r["trial"].startswith("bags/session-2#")]
    (monitor, recorder, watcher, play, label_ok, label_bad, train, swap, refused,
     play_next) = (c for _, c in steps)
    assert label_ok.endswith("label success") and label_bad.endswith("label failure")
    try:
        terminals = [sh.start(monitor, "t1.log"), sh.start(recorder, "t2.log"),
                     sh.start(watcher, "t3.log")]
        assert _ready(sh.env), sh.log("t1.log")[-2000:]
        player = sh.start(play, "t4.log")
        cell = tmp_path / "demo" / "cell" / "LABELS.csv"
        for k, outcome in enumerate(truth):  # each trial labelled as it ends
            _wait(lambda k=k: len(_rows(cell)) > k, 120, f"trial {k + 1} recorded", terminals)
            done = sh.run(label_ok if outcome == "success" else label_bad, timeout=60)
            assert done.returncode == 0, done.stderr
            assert f"{_rows(cell)[k]['trial']} labelled {outcome}" in done.stdout
        assert player.wait(timeout=120) == 0
        rows = _rows(cell)
        assert [r["outcome"] for r in rows] == truth  # every label landed on its trial
        again = sh.run(label_ok, timeout=60)  # a second label for the last trial
        assert again.returncode == 1 and f"labelled {truth[-1]!r} already" in again.stderr

        done = sh.run(train)
        assert done.returncode == 0, done.stderr[-2000:]
        done = sh.run(swap, timeout=60)
        assert done.returncode == 0 and "day2.npz taken" in done.stdout, done.stderr
        done = sh.run(refused, timeout=60)
        assert done.returncode == 1, done.stdout
        assert "refused: model not changed" in done.stderr and "hiro_snap" in done.stderr

        seen = len(sh.log("t3.log"))
        sh.start(play_next, "t4-next.log")
        first = "bags/session-1#1"
        _wait(lambda: re.search(rf"{re.escape(first)} +end ", sh.log("t3.log")[seen:]), 120,
              "the next trial's end verdict", terminals)
    finally:
        from rcbht_monitor.nodes.processes import stop_processes

        stop_processes(sh.procs)
    watched = sh.log("t3.log")
    before, after = watched[:seen], watched[seen:]
    verdicts = [line for line in after.splitlines() if f" {first} " in line]
    assert verdicts and all("model day2.npz" in line for line in verdicts)
    assert any(" supervised " in line for line in verdicts)  # the labels trained a classifier
    assert any(line.startswith("ERROR") and " FAILURE " in line and "model day1.npz" in line
               for line in before.splitlines())  # the day-1 bundle's confident failures
    assert "rcbht: model: model swapped at trial" in after
    assert sum("rcbht: labels:" in line and "labelled" in line
               for line in watched.splitlines()) >= len(truth)
