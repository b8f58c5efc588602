"""A trial's checkpoint encodings and what the bundle decides on at each: the state summary
plus the failure-pattern features (the checkpoints themselves: :mod:`.stream`)."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rcbht_monitor.features.counts import summarise
from rcbht_monitor.features.pattern import pattern_or_empty
from rcbht_monitor.features.prefix import PrefixTable, table_of
from rcbht_monitor.features.stream import Checkpoint, walk
from rcbht_monitor.io.labels import Labels
from rcbht_monitor.io.playback import first_sample
from rcbht_monitor.io.sources import TrialRef, find_inputs
from rcbht_monitor.io.trials import Trial, at_period
from rcbht_monitor.taxonomy.config import TaxonomyConfig


def checkpoint_summary(enc, pattern) -> dict[str, Any]:
    """Everything a bundle needs to decide at a checkpoint, as JSON types: the label-count
    summary plus the failure-pattern features (the online composer sends exactly this).

    Args:
        enc: the checkpoint's (prefix) encoding.
        pattern: the failure-pattern features (None, from the composer: those of the trial
            run's previous summary).
    """
    return {**summarise(enc),
            "pattern": None if pattern is None else [float(v) for v in pattern]}


def approach_samples(trial: Trial) -> tuple[np.ndarray, np.ndarray]:
    """The samples before the second state's first sample (all of them if it never comes)."""
    states = trial.reached_states()
    n = first_sample(trial.t, states[1][1]) if len(states) > 1 else len(trial.t)
    return trial.t[:n], trial.wrench[:n]


@dataclass
class EncodedTrial:
    """A trial with the encodings of all its checkpoints, its pattern features and, when
    asked for, its anytime prefix table -- all from one pass of the encoder."""

    trial: Trial
    checkpoints: dict[str, Checkpoint]
    pattern: np.ndarray
    prefixes: PrefixTable | None = None

    @classmethod
    def of(cls, trial: Trial, cfg: TaxonomyConfig, period: float | None = None
           ) -> EncodedTrial:
        """Encode ``trial``, brought to the task's sample period first (:func:`at_period`).

        Args:
            trial: the trial.
            cfg: the taxonomy (its task gives the period and the states).
            period: also encode its anytime prefixes on a grid of this period (s); None: no
                prefixes.
        """
        trial = at_period(trial, cfg.task.sample_period)
        cps: list[Checkpoint] = []

        def prefixes():  # grid snapshots, turned into feature rows as they come
            for kind, what, n, enc in walk(trial, cfg, period):
                if kind == "checkpoint":
                    cps.append(what)
                else:
                    yield what, n, enc

        table = table_of(trial, cfg, period, prefixes()) if period else None
        if not period:
            list(prefixes())
        return cls(trial, {c.name: c for c in cps},
                   np.asarray(pattern_or_empty(*approach_samples(trial))), table)


def _encode(ref: TrialRef, cfg: TaxonomyConfig, outcome: str | None, period: float | None
            ) -> EncodedTrial:
    return EncodedTrial.of(ref.load(cfg.task, outcome), cfg, period)


def encode_trials(paths: Iterable[str | Path], cfg: TaxonomyConfig, outcome: str | None = None,
                  report: Callable[[Any], None] | None = None, progress: bool = False,
                  period: float | None = None, n_jobs: int = 1, labels: Labels | None = None,
                  wrench_topic: str | None = None, state_topic: str | None = None,
                  require_outcome: bool = False) -> list[EncodedTrial]:
    """Load and encode every trial under ``paths``, in order.

    Args:
        paths: HIRO trials, datasets, bags, folders of them
            (:func:`~rcbht_monitor.io.sources.find_inputs`).
        cfg: the taxonomy.
        outcome: overrides every trial's outcome (None: each trial's own).
        report: receives each trial's warnings (None: printed).
        progress: show a progress bar.
        period: also their anytime prefixes on this grid (:meth:`EncodedTrial.of`).
        n_jobs: processes encoding them.
        labels, wrench_topic, state_topic, require_outcome: as
            :func:`~rcbht_monitor.io.sources.find_inputs`.

    Raises:
        FileNotFoundError, NotADirectoryError, BagError, LabelError: as
            :func:`~rcbht_monitor.io.sources.find_inputs`.
    """
    from tqdm import tqdm

    refs = find_inputs(paths, cfg.task, labels, wrench_topic, state_topic, report or print,
                       require_outcome)
    if n_jobs == 1 or len(refs) < 2:
        jobs = (_encode(r, cfg, outcome, period) for r in refs)
    else:
        import joblib

        run = joblib.Parallel(n_jobs=n_jobs, return_as="generator")
        jobs = run(joblib.delayed(_encode)(r, cfg, outcome, period) for r in refs)
    out = []
    for e in tqdm(jobs, total=len(refs), desc="encoding", unit="trial",
                  disable=not progress):
        for w in e.trial.warnings:
            if report:
                report(w)
        out.append(e)
    return out


def trial_checkpoints(trial: Trial, config: TaxonomyConfig) -> list[Checkpoint]:
    """The checkpoints of a trial in time order, the ``end`` checkpoint last."""
    return [cp for _, cp, _, _ in walk(trial, config)]
