"""A contact-gated, per-state anytime alarm policy (evaluated offline; the monitor and the
shipped bundle use :class:`~rcbht_monitor.learn.policy.AlarmPolicy`).

Alarm at a grid evaluation only once first contact has been detected by then
(:func:`~rcbht_monitor.features.prefix.first_contact`, causal: the 50 ms moving mean of |F|
up to the grid time), when ``p_failure`` has reached the threshold of the current state for
``k`` gated evaluations in a row. So it never alarms before contact. The first state (HIRO:
Approach, where most failures end) gets its own threshold; every later state shares one.
Chosen on the training trials' out-of-fold ``p`` like the shipped policy
(:func:`~rcbht_monitor.learn.policy.choose_policy`): per ``k``, each threshold is the
smallest with no training success alarming among the evaluations it governs, plus the logit
margin; then the ``k`` alarming most training failures, then the earliest median alarm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rcbht_monitor.features.prefix import PrefixTable
from rcbht_monitor.learn.policy import K_CHOICES, MARGIN_LOGIT, THRESHOLD_CAP, _logit, _run_stat


@dataclass(frozen=True)
class ContactStatePolicy:
    """Alarm after contact when ``p >= first`` (first state) or ``p >= later`` (later
    states) for ``k`` gated evaluations in a row."""

    first: float
    later: float
    k: int = 1

    def thresholds(self, state: np.ndarray) -> np.ndarray:
        return np.where(np.asarray(state) == 0, self.first, self.later)

    def first_alarm_table(self, tb: PrefixTable, p: np.ndarray) -> int | None:
        """Index of the grid evaluation of ``tb`` at which it alarms, or None."""
        hit = gated(tb) & (np.asarray(p) >= self.thresholds(tb.state))
        run = 0
        for j, h in enumerate(hit):
            run = run + 1 if h else 0
            if run >= self.k:
                return j
        return None

    def to_dict(self) -> dict:
        return {"threshold_first_state": self.first, "threshold_later": self.later,
                "k": self.k, "gate": "contact"}


def gated(tb: PrefixTable) -> np.ndarray:
    """The grid evaluations at or after the trial's first contact."""
    if tb.contact is None:
        return np.zeros(len(tb.times), bool)
    return tb.times >= tb.contact


def _threshold(stats: Sequence[float], margin: float) -> float:
    top = max(max(stats, default=0.5), 0.5)
    return min(THRESHOLD_CAP, max(0.5, 1 / (1 + math.exp(-(_logit(top) + margin)))))


def _masked(tb: PrefixTable, p: np.ndarray, first: bool) -> np.ndarray:
    keep = gated(tb) & ((tb.state == 0) if first else (tb.state != 0))
    return np.where(keep, p, 0.0)


def choose_contact_policy(tables: Sequence[PrefixTable], p: Sequence[np.ndarray],
                          ks: Sequence[int] = K_CHOICES, margin: float = MARGIN_LOGIT
                          ) -> ContactStatePolicy:
    """The policy from the training ``tables`` and their out-of-fold ``p`` (module doc)."""
    succ = [(tb, q) for tb, q in zip(tables, p) if tb.label == 0]
    fail = [(tb, q) for tb, q in zip(tables, p) if tb.label == 1]
    best, key = None, None
    for k in ks:
        pol = ContactStatePolicy(
            _threshold([_run_stat(_masked(tb, q, True), k) for tb, q in succ], margin),
            _threshold([_run_stat(_masked(tb, q, False), k) for tb, q in succ], margin), k)
        delays = []
        for tb, q in fail:
            j = pol.first_alarm_table(tb, q)
            delays.append(tb.times[j] - tb.t0 if j is not None else math.inf)
        rank = (-float(np.mean(np.isfinite(delays))) if delays else 0.0,
                float(np.median(delays)) if delays else math.inf, k)
        if key is None or rank < key:
            best, key = pol, rank
    assert best is not None
    return best
