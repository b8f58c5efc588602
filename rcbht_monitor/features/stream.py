"""One streaming pass of the encoder over a trial: the encodings of its checkpoints and of its
anytime grid prefixes, snapshots of one :class:`~rcbht_monitor.taxonomy.encoder.Encoder` fed
the samples in order -- what the online segmenter holds at those moments.

**Checkpoints.** A trial gets a verdict at the end of every controller state of its task it
reached and at its end (``end``). A state ends
when the next one starts or when the data ends, so the state still running at the end of the
trial gets its verdict then. A state is *reached* when it starts strictly before the last
sample; start times beyond the data (most SIM failures) are never reached. A checkpoint's
encoding is that of the trial *up to* it: the samples before the next state's first sample, by
the rule the wrench player announces states with
(:func:`~rcbht_monitor.io.playback.first_sample`).

**Evaluation grid** (:func:`grid_times`). The anytime monitor evaluates exactly on the grid
``g_j = t0 + j * eval_period`` (``j = 1, 2, ...``, ``g_j <= t_last``) of *message* time from
the first sample ``t0``, computed in integer nanoseconds (sample stamps are on the ns grid).
The prefix evaluated at ``g_j`` holds every sample with ``t <= g_j`` and every controller
state whose (snapped) start is at or before the last of those samples. A grid time whose prefix
holds the same samples as the one before it is not evaluated (:func:`grid_prefixes`): a gap in
the stream (lost samples, a forward jump of the sensor's stamps) costs one evaluation, not one
per period of it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from rcbht_monitor.io.playback import first_sample
from rcbht_monitor.io.trials import Trial, at_period
from rcbht_monitor.taxonomy.config import TaxonomyConfig
from rcbht_monitor.taxonomy.encoder import Encoder, Encoding

EVAL_PERIOD = 0.1  # s of message time between anytime evaluations


@dataclass
class Checkpoint:
    """One verdict point: the state window ``[start, end]`` and the prefix encoding."""

    name: str
    start: float
    end: float
    encoding: Encoding
    n_samples: int


def to_ns(t: np.ndarray | float) -> np.ndarray:
    return np.round(np.asarray(t, float) * 1e9).astype(np.int64)


def grid_times(t0: float, t_last: float, period: float = EVAL_PERIOD) -> np.ndarray:
    """The evaluation times ``t0 + j * period`` (j >= 1) up to ``t_last``, on the ns grid."""
    p_ns = int(round(period * 1e9))
    if p_ns <= 0:
        raise ValueError(f"eval_period must be positive, got {period}")
    t0_ns, last_ns = int(to_ns(t0)), int(to_ns(t_last))
    count = (last_ns - t0_ns) // p_ns
    return (t0_ns + p_ns * np.arange(1, count + 1, dtype=np.int64)) / 1e9


def grid_prefixes(t: np.ndarray, period: float = EVAL_PERIOD) -> tuple[np.ndarray, np.ndarray]:
    """The evaluated grid times of a trial and, for each, the number of samples with
    ``t <= g``: every grid time but those whose prefix holds the same samples as the grid
    time before it."""
    g = grid_times(float(t[0]), float(t[-1]), period)
    n = np.searchsorted(to_ns(t), to_ns(g), side="right")
    new = np.ones(len(n), bool)
    new[1:] = n[1:] != n[:-1]
    return g[new], n[new]


def walk(trial: Trial, cfg: TaxonomyConfig, period: float | None = None,
         checkpoints: bool = True) -> Iterator[tuple[str, object, int, Encoding]]:
    """Snapshots of one encoder fed ``trial``'s samples in order, in sample order (a grid
    prefix before a checkpoint of the same sample count). A checkpoint's encoding equals the
    offline encoding of its prefix.

    Args:
        trial: the trial, brought to the task's sample period first (:func:`at_period`).
        cfg: the taxonomy.
        period: the grid's period (s); None: no grid prefixes.
        checkpoints: also the checkpoints.

    Yields:
        ``("prefix", grid time, samples, encoding)`` at every grid time and
        ``("checkpoint", Checkpoint, samples, encoding)`` at the end of every reached state
        and at ``end``.
    """
    trial = at_period(trial, cfg.task.sample_period)
    t, w = trial.t, trial.wrench
    states = trial.reached_states()
    marks: list[tuple[int, int, object]] = []  # (samples, 0 prefix / 1 checkpoint, what)
    if period:
        g, ns = grid_prefixes(t, period)
        marks += [(int(n), 0, float(gj)) for gj, n in zip(g, ns)]
    if checkpoints:
        marks += [(first_sample(t, states[j + 1][1]), 1, j) for j in range(len(states) - 1)]
    marks.sort(key=lambda m: (m[0], m[1]))  # stable: checkpoints stay in state order
    enc = Encoder(cfg)
    pushed = si = 0
    for n, kind, what in marks:
        enc.push_block(t[pushed:n], w[pushed:n])
        pushed = n
        if kind == 0:
            while si < len(states) and states[si][1] <= t[n - 1]:
                enc.push_state(*states[si])
                si += 1
            yield "prefix", what, n, enc.snapshot()
        else:
            j = int(what)  # a checkpoint holds the states up to its own (zero-length ones too)
            while si <= j:
                enc.push_state(*states[si])
                si += 1
            snap = replace(enc.snapshot(), finished=True)  # as the offline encoding of it
            yield "checkpoint", Checkpoint(states[j][0], states[j][1], states[j + 1][1], snap,
                                           n), n, snap
    if not checkpoints:
        return
    enc.push_block(t[pushed:], w[pushed:])
    for s in states[si:]:
        enc.push_state(*s)
    full = enc.finish()
    n = len(t)
    yield "checkpoint", Checkpoint(states[-1][0], states[-1][1], trial.t_end, full, n), n, full
    yield "checkpoint", Checkpoint("end", float(t[0]), trial.t_end, full, n), n, full
