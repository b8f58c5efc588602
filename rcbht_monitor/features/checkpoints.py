"""Checkpoints: where a trial gets a verdict, and the encoding the verdict is computed from.

A trial gets a verdict at the end of every controller state it reached (``approach``,
``rotation``, ``insertion``, ``mating``) and at its end (``end``). A state ends when the next
one starts or when the data ends, so the state still running at the end of the trial gets its
verdict then. A state is *reached* when it starts strictly before the last sample; start times
beyond the data (most SIM failures) are never reached. Each checkpoint's encoding is the
encoding of the trial *up to* that checkpoint (samples before the next state's start), exactly
what the streaming encoder holds online at that moment.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rcbht_monitor.features.counts import summarise
from rcbht_monitor.features.pattern import pattern_or_empty
from rcbht_monitor.taxonomy.config import TaxonomyConfig
from rcbht_monitor.taxonomy.encoder import STATES, Encoding, encode
from rcbht_monitor.trials import Trial


def checkpoint_summary(enc, pattern) -> dict[str, Any]:
    """Everything a bundle needs to decide at a checkpoint, as JSON types: the label-count
    summary plus the failure-pattern features (the online composer sends exactly this; its
    ``pattern`` None means: those of the trial run's previous summary)."""
    return {**summarise(enc),
            "pattern": None if pattern is None else [float(v) for v in pattern]}


def approach_samples(trial: Trial) -> tuple[np.ndarray, np.ndarray]:
    """The samples before the second state's first sample (all of them if it never comes)."""
    states = trial.reached_states()
    n = int(np.searchsorted(trial.t, states[1][1], side="left")) if len(states) > 1 \
        else len(trial.t)
    return trial.t[:n], trial.wrench[:n]


@dataclass
class EncodedTrial:
    """A trial with the encodings of all its checkpoints and its pattern features."""

    trial: Trial
    checkpoints: dict[str, Checkpoint]
    pattern: np.ndarray

    @classmethod
    def of(cls, trial: Trial, cfg: TaxonomyConfig) -> EncodedTrial:
        return cls(trial, {c.name: c for c in trial_checkpoints(trial, cfg)},
                   np.asarray(pattern_or_empty(*approach_samples(trial))))


def encode_trials(paths: Iterable[str | Path], cfg: TaxonomyConfig, outcome: str | None = None,
                  report: Callable[[Any], None] | None = None,
                  progress: bool = False) -> list[EncodedTrial]:
    """Load and encode every trial under ``paths`` (trials or dataset folders)."""
    from tqdm import tqdm

    from rcbht_monitor.trials import find_trials, load_trial

    folders = []
    for p in paths:
        found, skipped = find_trials(p)
        folders += found
        for w in skipped:
            (report or print)(w)
    out = []
    for folder in tqdm(folders, desc="encoding", unit="trial", disable=not progress):
        trial = load_trial(folder, outcome=outcome)
        for w in trial.warnings:
            if report:
                report(w)
        out.append(EncodedTrial.of(trial, cfg))
    return out


CHECKPOINTS = (*STATES, "end")


@dataclass
class Checkpoint:
    """One verdict point: the state window ``[start, end]`` and the prefix encoding."""

    name: str
    start: float
    end: float
    encoding: Encoding
    n_samples: int


def trial_checkpoints(trial: Trial, config: TaxonomyConfig) -> list[Checkpoint]:
    """The checkpoints of a trial in time order, the ``end`` checkpoint last."""
    states = trial.reached_states()
    full = encode(trial.t, trial.wrench, states, config=config)
    out = []
    for j, (name, start) in enumerate(states):
        if j + 1 < len(states):
            end = states[j + 1][1]
            n = int(np.searchsorted(trial.t, end, side="left"))
            enc = encode(trial.t[:n], trial.wrench[:n], states[:j + 1], config=config)
        else:
            end, n, enc = trial.t_end, len(trial.t), full
        out.append(Checkpoint(name, start, end, enc, n))
    out.append(Checkpoint("end", float(trial.t[0]), trial.t_end, full, len(trial.t)))
    return out
