"""The one stream a trial is played as: wrench samples in order, and the controller states
announced just before the sample they start at -- of a trial folder or a rosbag2 bag
(reading either: :mod:`.loading`).

The wrench player publishes it, the segmenter core is fed it offline
(:func:`rcbht_monitor.online.segmenter.segmenter_messages`), and the offline checkpoints use its
rule (:func:`announce_at`): a state starts at the first sample at or after its start time; a
state whose start lies after the last sample is never announced.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from rcbht_monitor.io.trials import Trial, TrialWarning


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
