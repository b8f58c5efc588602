"""The one stream a trial is played as: wrench samples in order, and the controller states
announced just before the sample they start at -- from a trial folder or a rosbag2 bag.

The wrench player publishes it, the segmenter core is fed it offline
(:func:`rcbht_monitor.online.segmenter.segmenter_messages`), and the offline checkpoints use its
rule (:func:`announce_at`): a state starts at the first sample at or after its start time; a
state whose start lies after the last sample is never announced.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rcbht_monitor.io.trials import (
    TORQUES,
    TRIAL_FOLDER,
    Trial,
    TrialWarning,
    load_trial,
    require_folder,
)


@dataclass
class Playback:
    """What the player publishes: samples (``t`` from the first, s), and the states announced
    before sample k (``state_at``)."""

    trial_id: str
    t: np.ndarray
    wrench: np.ndarray
    state_at: dict[int, list[str]]
    warnings: list[TrialWarning] = field(default_factory=list)

    def events(self) -> Iterator[tuple[int, list[str]]]:
        """``(k, states announced just before sample k)`` for every sample, in order."""
        for k in range(len(self.t)):
            yield k, self.state_at.get(k, [])

    def states_reached(self) -> int:
        """How many distinct states are announced (each gets a verdict, as does the end)."""
        return len({s for names in self.state_at.values() for s in names})


def first_sample(t: np.ndarray, start: float) -> int:
    """The index of the first sample at or after ``start`` (``len(t)`` when none is)."""
    return int(np.searchsorted(t, start, side="left"))


def announce_at(t: np.ndarray, states: Sequence[tuple[str, float]]) -> dict[int, list[str]]:
    """Sample index -> the states announced just before it: each state at its
    :func:`first_sample` (``t`` and the starts in the same unit); none after the last sample."""
    out: dict[int, list[str]] = defaultdict(list)
    for name, start in states:
        k = first_sample(t, start)
        if k < len(t):
            out[k].append(name)
    return dict(out)


def playback_of(trial: Trial) -> Playback:
    """A loaded trial as a playback (its reached states)."""
    return Playback(trial.id, trial.t, trial.wrench, announce_at(trial.t, trial.reached_states()),
                    list(trial.warnings))


def is_bag(path: Path) -> bool:
    """A rosbag2 bag: a ``.mcap`` / ``.db3`` file or a folder holding ``metadata.yaml``."""
    return path.suffix in (".mcap", ".db3") or (path / "metadata.yaml").is_file()


def load_playback(path: str | Path, task=None) -> Playback:
    """A trial folder (its states those of ``task``, default the default task) or a rosbag2
    bag (MCAP or sqlite3) as a playback.

    Raises:
        NotADirectoryError: ``path`` is a file other than a bag.
        FileNotFoundError: nothing exists at ``path``, or the folder has no R_Torques.dat.
        BagError: a bag without the topics, or unreadable.
    """
    path = Path(path)
    if is_bag(path):
        from rcbht_monitor.io.bags import read_bag

        return read_bag(path)
    require_folder(path, f"{TRIAL_FOLDER}, or a rosbag2 bag (a folder holding "
                         "metadata.yaml, or a .mcap / .db3 file)")
    return playback_of(load_trial(path, task=task))


def load_playbacks(path: str | Path, task=None) -> list[Playback]:
    """Every trial under ``path`` as playbacks: a trial folder, a rosbag2 bag (split into its
    trials by ``task``'s states on its topics, :func:`~rcbht_monitor.io.bags.read_bag_trials`),
    or a folder of them (a dataset, a folder of datasets or of bags; in order, as every
    command finds them: :func:`~rcbht_monitor.io.sources.find_inputs`).

    Raises as :func:`load_playback` and :func:`~rcbht_monitor.io.bags.read_bag_trials`;
    FileNotFoundError for a folder holding no trial.
    """
    path = Path(path)
    if is_bag(path):
        from rcbht_monitor.io.bags import read_bag_trials

        trials, warns = read_bag_trials(path, task)
    elif (path.is_dir() and not (path / TORQUES).is_file()) or not path.exists():
        # a folder of trials or bags, or <bag>#<n> (a missing path is reported by its finder)
        trials, warns = _trials_under(path, task)
    else:
        return [load_playback(path, task)]
    plays = [playback_of(t) for t in trials]
    if plays:
        plays[0].warnings.extend(warns)
    return plays


def _trials_under(folder: Path, task) -> tuple[list[Trial], list[TrialWarning]]:
    from rcbht_monitor.io.sources import find_inputs

    warns: list[TrialWarning] = []
    refs = find_inputs([folder], task, report=warns.append)
    if not refs:
        names = ", ".join(sorted(p.name for p in folder.iterdir())[:10]) or "nothing"
        raise FileNotFoundError(f"{folder}: no trial folder (holding {TORQUES}) or bag in it "
                                f"(found: {names})")
    return [ref.load(task) for ref in refs], warns
