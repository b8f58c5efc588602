"""Task files and multi-trial bags for the bag and labels tests (written in tmp_path)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import yaml

from rcbht_monitor.io.bags import write_bag
from rcbht_monitor.io.playback import playback_of
from rcbht_monitor.io.synthetic import synthetic_trial
from rcbht_monitor.io.trials import Trial
from rcbht_monitor.taxonomy.task import Task, default_task_path, load_task

TOPICS = {"wrench": "/ft/wrench", "state": "/cell/state"}
CELL_STATES = ["Reach", "Turn", "Push", "Seat"]


def task_file(folder: Path, name: str = "task.yaml", **fields) -> Task:
    """The default task file with ``fields`` changed (e.g. ``states=[...]``), written to
    ``folder / name`` and loaded."""
    raw = yaml.safe_load(default_task_path().read_text())
    raw.update(fields)
    path = folder / name
    path.write_text(yaml.safe_dump(raw))
    return load_task(path)


def cell_task(folder: Path) -> Task:
    """A task unlike HIRO's in its names: states Reach/Turn/Push/Seat, end state ``done``,
    topics /ft/wrench and /cell/state."""
    return task_file(folder, states=CELL_STATES, end_states=["done", "abort"], topics=TOPICS)


def renamed(trial: Trial, names: list[str]) -> Trial:
    """``trial`` with its states named ``names`` (as a controller would announce them)."""
    return replace(trial, state_names=tuple(names))


def synthetic_trials() -> list[Trial]:
    """Two successes (four states) and a failure (approach only), short."""
    return [synthetic_trial("success", seed=1, duration=3.0),
            synthetic_trial("failure", seed=2, duration=2.0),
            synthetic_trial("success", seed=3, duration=3.0)]


def cell_bag(path: Path, trials: list[Trial], names=("REACH", " turn ", "Push", "seat"),
             **kw) -> Path:
    """``trials`` as one bag of the cell task (states announced as ``names``: other case,
    blanks), on its topics."""
    kw = {"wrench_topic": TOPICS["wrench"], "state_topic": TOPICS["state"],
          "end_state": "done", "start": 1.7e9, **kw}
    return write_bag(path, [playback_of(renamed(t, list(names))) for t in trials], **kw)
