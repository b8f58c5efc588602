"""Anytime prefixes: the evaluation grid, first contact, prefix features and prefix tables.
numpy only (no scikit-learn).

**Evaluation grid**: :mod:`rcbht_monitor.features.stream` (:func:`grid_times`). Nothing but
the grid triggers an evaluation: not primitive closures (they would make "k consecutive
evaluations" mean a different time span in every trial) and not the trial end (at most one
period of data, less than 0.1 s by default, at the end of a trial is never scored). Training,
evaluation and the online node therefore see exactly the same prefixes.

**Prefix features** (:func:`prefix_features`) are a function of the prefix :class:`Encoding`
alone (an ``Encoder.snapshot()`` at the grid time = ``encode(t[:n], wrench[:n], states so
far)``), built so that they do not simply grow with elapsed time: label counts of the
segment, motion-composite and low-level-behaviour layers per axis over three windows,

- the trailing ``trailing`` seconds (1 s), as counts per second of the window,
- the current controller state so far, as shares of the axis's labels in that layer,
- the whole prefix, as shares,

plus the signal range (max - min of the segment lines) per axis in each window, the current
state one-hot, and ``log(1 + time in the current state)``. The first ``warmup`` seconds (0.5
s) of a trial are outside every window (elements overlapping them only partly still count):
the SIM sensor starts with a short ramp from 0 in the successes and in some of the failures
but not in the others, a recording artefact that would otherwise separate the classes before
anything has happened.

**First contact** (:func:`first_contact`): the first sample, after the warm-up, where the
50 ms causal moving mean of ``|F|`` differs by more than the task's ``contact_force`` (HIRO:
2 N) from its median over the first 0.5 s. Training labels a failure trial's prefixes from there on
(:meth:`PrefixTable.train_rows`; :mod:`rcbht_monitor.learn.prefix_model` explains why).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
import zipfile
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from rcbht_monitor.features.counts import LAYER_LABELS, window_counts
from rcbht_monitor.features.labels import label_of
from rcbht_monitor.features.stream import EVAL_PERIOD, walk
from rcbht_monitor.io.trials import Trial, at_period
from rcbht_monitor.taxonomy.config import TaxonomyConfig, load_config
from rcbht_monitor.taxonomy.encoder import Encoding
from rcbht_monitor.taxonomy.task import CONTACT_FORCE, Task

WARMUP = 0.5  # s at the start of a trial outside every feature window
TRAILING = 1.0  # s, the trailing feature window
CONTACT_N = CONTACT_FORCE  # N, first-contact threshold on |F| off its start level (default)
CONTACT_BASE = 0.5  # s, the start level is the median |F| over the first CONTACT_BASE s
CONTACT_SMOOTH = 0.05  # s, causal moving mean of |F| for the contact test
LAYERS = ("segments", "composites", "behaviors")
WINDOW_NAMES = ("trailing", "state", "prefix")
LABELLINGS = ("after_contact", "evidence")
LABELLING = "after_contact"
FEATURES_VERSION = "anytime-features/1"
DEFAULT_CACHE = Path("/tmp/rcbht_anytime_cache")


def states_until(states: Sequence[tuple[str, float]], t_last: float) -> list[tuple[str, float]]:
    """The states (snapped starts, as :meth:`Trial.reached_states`) started by ``t_last``."""
    return [(name, s) for name, s in states if s <= t_last]


class ContactDetector:
    """First contact, streaming and causal: push each sample at the task's period in order;
    :attr:`contact` is the time of the first contact once detected (None before).

    The rule (the module doc): the start level is the median ``|F|`` of the samples within
    ``base`` s of the first one, known once they have passed (``base <= warmup``); from
    ``warmup`` s on, a sample whose ``smooth`` s causal moving mean of ``|F|`` (the last
    ``round(smooth / period)`` samples) is more than ``threshold`` N off that level is the
    first contact. Times are compared in integer nanoseconds from the first sample, so the
    online segmenter (message time) and the offline trial (file time) agree exactly; this one
    class is both (:func:`first_contact` runs it over a whole trial)."""

    def __init__(self, threshold: float = CONTACT_N, period: float = 0.005,
                 base: float = CONTACT_BASE, smooth: float = CONTACT_SMOOTH,
                 warmup: float = WARMUP) -> None:
        if base > warmup:
            raise ValueError(f"contact base ({base} s) must not exceed the warm-up "
                             f"({warmup} s): the level must be known when the test starts")
        self.threshold = float(threshold)
        self.base_ns, self.warmup_ns = int(round(base * 1e9)), int(round(warmup * 1e9))
        self.recent: deque[float] = deque(maxlen=max(1, int(round(smooth / period))))
        self.start: list[float] = []  # |F| of the first ``base`` s
        self.level: float | None = None
        self.t0_ns: int | None = None
        self.contact: float | None = None

    def push(self, t: float, force: Sequence[float]) -> float | None:
        """One sample (time in s, at least the three forces); the contact time or None."""
        if self.contact is not None:
            return self.contact
        f = math.sqrt(float(force[0]) ** 2 + float(force[1]) ** 2 + float(force[2]) ** 2)
        t_ns = int(round(t * 1e9))
        if self.t0_ns is None:
            self.t0_ns = t_ns
        self.recent.append(f)
        since = t_ns - self.t0_ns
        if since <= self.base_ns:
            self.start.append(f)
        if since >= self.warmup_ns:
            if self.level is None:
                self.level, self.start = float(np.median(self.start)), []
            if abs(sum(self.recent) / len(self.recent) - self.level) > self.threshold:
                self.contact = t
        return self.contact


def first_contact(trial: Trial, threshold: float = CONTACT_N, period: float | None = None,
                  base: float = CONTACT_BASE, smooth: float = CONTACT_SMOOTH,
                  warmup: float = WARMUP) -> float | None:
    """Time of the first contact: :class:`ContactDetector` over the samples of ``trial``.

    Args:
        trial: the trial; at the task's period
            (:func:`~rcbht_monitor.io.trials.at_period`) for what the online segmenter finds.
        period: the sample period the moving mean counts its samples with (None: the
            trial's period, else its median sample step).
        threshold, base, smooth, warmup: as :class:`ContactDetector`.

    Returns:
        The time of the first contact, or None when there is none.
    """
    if period is None:
        period = trial.period or (float(np.median(np.diff(trial.t))) if len(trial.t) > 1
                                  else smooth)
    det = ContactDetector(threshold, period, base, smooth, warmup)
    for t, w in zip(trial.t.tolist(), trial.wrench[:, :3].tolist()):
        if det.push(t, w) is not None:
            break
    return det.contact


def trial_contact(trial: Trial, cfg: TaxonomyConfig) -> float | None:
    """The first contact of ``trial`` as the online segmenter finds it: on the trial at the
    task's sample period, with the task's ``contact_force``."""
    period = cfg.task.sample_period
    return first_contact(at_period(trial, period), cfg.task.contact_force, period)


def contact_deviation(trial: Trial, base: float = CONTACT_BASE,
                      smooth: float = CONTACT_SMOOTH) -> np.ndarray:
    """Per sample, how far (N) the causal moving mean of ``|F|`` is from its start level:
    what :func:`first_contact` compares with its threshold (vectorised, for statistics over
    whole trials; the contact time itself is always :class:`ContactDetector`'s).

    Args:
        trial: the trial.
        base: s; the start level is the median ``|F|`` over the first ``base`` s.
        smooth: s, the moving mean's window.
    """
    t, f = trial.t, np.linalg.norm(trial.wrench[:, :3], axis=1)
    t0 = float(t[0])
    level = float(np.median(f[t <= t0 + base]))
    period = float(np.median(np.diff(t))) if len(t) > 1 else smooth
    k = max(1, int(round(smooth / period)))
    csum = np.concatenate([[0.0], np.cumsum(f)])
    idx = np.arange(len(f))
    lo = np.maximum(0, idx + 1 - k)
    mean = (csum[idx + 1] - csum[lo]) / (idx + 1 - lo)
    return np.abs(mean - level)


def feature_names(axes: Sequence[str], states: Sequence[str]) -> list[str]:
    """Names of :func:`prefix_features`, ``window:layer:axis:label`` and the extras (one
    indicator per state of the task)."""
    out = []
    for w in WINDOW_NAMES:
        out += [f"{w}:{layer}:{ax}:{lab}" for layer in LAYERS for ax in axes
                for lab in LAYER_LABELS[layer]]
        out += [f"{w}:range:{ax}" for ax in axes]
    return out + [f"state:{s}" for s in states] + ["log1p_time_in_state"]


def current_state(enc: Encoding) -> tuple[str, float]:
    """The state the prefix is in and its start (the task's first state at the first sample
    if none)."""
    started = [(n, s) for n, s in enc.states if s <= enc.t_end and n in enc.task_states]
    return started[-1] if started else (enc.task_states[0], enc.t_start)


def prefix_features(enc: Encoding, warmup: float = WARMUP,
                    trailing: float = TRAILING) -> np.ndarray:
    """The feature vector of a prefix encoding (see the module doc; :func:`feature_names`)."""
    t_end = enc.t_end
    floor = enc.t_start + warmup
    state, s_start = current_state(enc)
    windows = [max(t_end - trailing, floor), max(s_start, floor), floor]
    counts, ranges = window_counts(enc, LAYERS, [float(w) for w in windows],
                                   [float(t_end)] * len(windows))
    parts = []
    for wi, w0 in enumerate(windows):
        active = t_end > w0
        for layer in LAYERS:
            block = np.zeros((len(enc.axes), len(LAYER_LABELS[layer])))
            if active:
                block[:] = counts[layer][wi]
                if wi == 0:
                    block /= max(t_end - w0, EVAL_PERIOD)
                else:
                    block /= np.maximum(block.sum(axis=1, keepdims=True), 1.0)
            parts.append(block.ravel())
        parts.append(np.array([r[wi] for r in ranges], float) if active
                     else np.zeros(len(enc.axes)))
    onehot = np.array([float(state == s) for s in enc.task_states])
    parts += [onehot, np.array([math.log1p(max(t_end - s_start, 0.0))])]
    return np.concatenate(parts)


@dataclass
class PrefixTable:
    """Every grid prefix of one trial: times, sample counts, features and the trial facts."""

    trial_id: str
    dataset: str
    label: int  # 1 failure, 0 success, -1 unknown (a trial only predicted)
    times: np.ndarray  # (m,) grid times
    n: np.ndarray  # (m,) samples in each prefix
    X: np.ndarray  # (m, d) prefix features
    state: np.ndarray  # (m,) index into STATES of the current state
    t0: float
    t_end: float
    contact: float | None
    state_starts: list[tuple[str, float]] = field(default_factory=list)

    @property
    def duration(self) -> float:
        return self.t_end - self.t0

    def train_rows(self, labelling: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The rows used for training and their labels (see the module doc, ``LABELLINGS``)."""
        labelling = labelling or LABELLING
        if labelling not in LABELLINGS:
            raise ValueError(f"labelling must be one of {LABELLINGS}, got {labelling!r}")
        ones = np.ones(len(self.times), bool)
        if self.label == 0:
            return ones, np.zeros(len(self.times), int)
        after = self.times >= self.contact if self.contact is not None else ~ones
        if labelling == "evidence":
            return ones, after.astype(int)
        return after, np.ones(len(self.times), int)


def _cache_key(trial: Trial, cfg: TaxonomyConfig, period: float) -> str:
    h = hashlib.sha256()
    blob = {"v": FEATURES_VERSION, "id": trial.id, "profile": cfg.profile.name,
            "thresholds": cfg.profile.thresholds, "period": period, "warmup": WARMUP,
            "trailing": TRAILING,
            "contact": [cfg.task.contact_force, CONTACT_BASE, CONTACT_SMOOTH],
            "states": trial.reached_states()}
    if cfg.profile.ss_cutoff is not None:  # only then: the keys of other profiles unchanged
        blob["ss_cutoff"] = cfg.profile.ss_cutoff
    if cfg.profile.noise_floor is not None:
        blob["noise_floor"] = cfg.profile.noise_floor
    h.update(json.dumps(blob, sort_keys=True, default=list).encode())
    h.update(np.ascontiguousarray(trial.t).tobytes())
    h.update(np.ascontiguousarray(trial.wrench).tobytes())
    return h.hexdigest()[:32]


def stream_prefixes(trial: Trial, cfg: TaxonomyConfig,
                    period: float = EVAL_PERIOD) -> Iterator[tuple[float, int, Encoding]]:
    """``(grid time, samples, snapshot)`` of every grid prefix (:func:`.stream.walk`)."""
    for kind, what, n, enc in walk(trial, cfg, period, checkpoints=False):
        if kind == "prefix":
            yield what, n, enc


def table_of(trial: Trial, cfg: TaxonomyConfig, period: float,
             prefixes: Iterable[tuple[float, int, Encoding]]) -> PrefixTable:
    """The :class:`PrefixTable` of a trial from its grid prefixes."""
    times, ns, rows, st = [], [], [], []
    for g, n, enc in prefixes:
        times.append(g)
        ns.append(n)
        rows.append(prefix_features(enc))
        st.append(cfg.states.index(current_state(enc)[0]))
    d = len(feature_names(cfg.axes, cfg.states))
    label = label_of(trial) if trial.outcome is not None else -1  # -1: unknown (predict)
    return PrefixTable(trial.id, trial.dataset, label, np.array(times, float),
                       np.array(ns, int), np.array(rows, float).reshape(-1, d),
                       np.array(st, int), float(trial.t[0]), trial.t_end,
                       trial_contact(trial, cfg),
                       trial.reached_states())


def prefix_table(trial: Trial, cfg: TaxonomyConfig, period: float = EVAL_PERIOD,
                 cache_dir: str | Path | None = DEFAULT_CACHE) -> PrefixTable:
    """The :class:`PrefixTable` of a trial (streamed snapshots), cached on disk by content.

    Args:
        trial: the trial.
        cfg: the taxonomy.
        period: the grid's period (s).
        cache_dir: where the table is cached (None: not cached).
    """
    path = None
    if cache_dir is not None:
        path = Path(cache_dir) / f"{_cache_key(trial, cfg, period)}.npz"
        if path.is_file():
            try:  # the contact recomputed (cheap): tables cached before it ran at the period
                return replace(_load_table(path), contact=trial_contact(trial, cfg))
            except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile):  # broken: redo
                pass
    table = table_of(trial, cfg, period, stream_prefixes(trial, cfg, period))
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{time.time_ns()}.tmp.npz")
        _save_table(table, tmp)
        tmp.replace(path)
    return table


_TABLE_ARRAYS = ("times", "n", "X", "state")


def _save_table(table: PrefixTable, path: Path) -> None:
    """A prefix table as plain arrays plus its facts as JSON (no pickle)."""
    facts = {"trial_id": table.trial_id, "dataset": table.dataset, "label": table.label,
             "t0": table.t0, "t_end": table.t_end, "contact": table.contact,
             "state_starts": [[n, s] for n, s in table.state_starts]}
    blob = np.frombuffer(json.dumps(facts).encode(), np.uint8)
    np.savez(path, facts=blob, **{k: getattr(table, k) for k in _TABLE_ARRAYS})


def _load_table(path: Path) -> PrefixTable:
    with np.load(path, allow_pickle=False) as z:
        facts = json.loads(z["facts"].tobytes())
        arrays = {k: z[k] for k in _TABLE_ARRAYS}
    starts = [(str(n), float(s)) for n, s in facts.pop("state_starts")]
    return PrefixTable(**facts, **arrays, state_starts=starts)


def _table_job(trial: Trial, profile: str, period: float, cache_dir,
               task: Task | None = None) -> PrefixTable:
    return prefix_table(trial, load_config(profile, task), period, cache_dir)


def prefix_tables(trials: Sequence[Trial], profile: str = "online",
                  period: float = EVAL_PERIOD, cache_dir: str | Path | None = DEFAULT_CACHE,
                  n_jobs: int = 2, progress: bool = False,
                  task: Task | None = None) -> list[PrefixTable]:
    """:func:`prefix_table` of many trials, longest first over processes.

    Args:
        trials: the trials.
        profile: the taxonomy profile of ``task`` they are encoded with.
        period: the grid's period (s).
        cache_dir: where the tables are cached (None: not cached).
        n_jobs: processes (1: in this one).
        progress: show a progress bar.
        task: the task (None: the default task).

    Returns:
        The tables, in the order of ``trials``.
    """
    from tqdm import tqdm

    order = sorted(range(len(trials)), key=lambda i: -len(trials[i].t))
    out: list[PrefixTable | None] = [None] * len(trials)
    if n_jobs == 1:
        for i in tqdm(order, desc="prefixes", unit="trial", disable=not progress):
            out[i] = _table_job(trials[i], profile, period, cache_dir, task)
        return out  # type: ignore[return-value]
    import joblib

    par = joblib.Parallel(n_jobs=n_jobs, return_as="generator")
    jobs = (joblib.delayed(_table_job)(trials[i], profile, period, cache_dir, task)
            for i in order)
    for i, table in tqdm(zip(order, par(jobs)), total=len(order), desc="prefixes",
                         unit="trial", disable=not progress):
        out[i] = table
    return out  # type: ignore[return-value]
