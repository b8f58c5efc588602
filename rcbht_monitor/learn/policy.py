"""The anytime alarm policy: alarm when ``p_failure >= threshold`` for ``k`` consecutive grid
evaluations, at most once per trial; and how the policy is chosen on training trials.

The policy is chosen on the training trials only, from out-of-fold ``p_failure`` sequences
(:func:`choose_policy`): for each ``k`` in ``K_CHOICES`` the threshold is the smallest that
gives at most ``floor(FA_TOLERANCE * n)`` false alarms on the ``n`` training successes
(default ``FA_TOLERANCE`` = 0: none), plus a margin of ``MARGIN_LOGIT`` in logit space (floor
0.5, cap 1 - 1e-6); then the ``k`` that alarms most training failures, ties broken by the
earlier median alarm, then the smaller k. One atypical training success (the 2012 SIM success,
rotation at 2.65 s instead of 3.77 s) pins the SIM threshold near the cap in most folds;
``FA_TOLERANCE = 1/20`` (1 of the 24-27 training successes of a fold may alarm) trades more
alarmed failures for more false alarms (docs/anytime.md).

numpy only."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AlarmPolicy:
    """Alarm when ``p_failure >= threshold`` for ``k`` consecutive grid evaluations."""

    threshold: float = 0.9
    k: int = 3

    def first_alarm(self, p: Sequence[float]) -> int | None:
        """Index of the evaluation at which the (single) alarm fires, or None."""
        run = 0
        for j, v in enumerate(p):
            run = run + 1 if v >= self.threshold else 0
            if run >= self.k:
                return j
        return None

    def start(self) -> AlarmState:
        """A fresh per-trial policy state for online stepping."""
        return AlarmState(self)

    def to_dict(self) -> dict:
        return {"threshold": self.threshold, "k": self.k}


@dataclass
class AlarmState:
    """Online policy state of one trial: ``step(p)`` once per grid evaluation."""

    policy: AlarmPolicy
    run: int = 0
    steps: int = 0
    fired: bool = False
    fired_at: int | None = None

    def step(self, p: float) -> bool:
        """Feed the next ``p_failure``; True exactly once, at the evaluation that alarms."""
        self.steps += 1
        if self.fired:
            return False
        self.run = self.run + 1 if p >= self.policy.threshold else 0
        if self.run >= self.policy.k:
            self.fired, self.fired_at = True, self.steps - 1
            return True
        return False


K_CHOICES = (1, 2, 3, 5)
MARGIN_LOGIT = 0.5
THRESHOLD_CAP = 1 - 1e-6
FA_TOLERANCE = 0.0  # 1 / 20: more failures alarmed, more false alarms (docstring)


def _run_stat(p: np.ndarray, k: int) -> float:
    """max over windows of k consecutive values of their min (-inf when fewer than k)."""
    if len(p) < k:
        return -math.inf
    if k == 1:
        return float(p.max())
    win = np.lib.stride_tricks.sliding_window_view(p, k)
    return float(win.min(axis=1).max())


def _logit(p: float) -> float:
    p = min(max(p, 1e-12), 1 - 1e-12)
    return math.log(p / (1 - p))


def choose_policy(success_p: Sequence[np.ndarray], failure_p: Sequence[np.ndarray],
                  failure_times: Sequence[np.ndarray], ks: Sequence[int] = K_CHOICES,
                  margin: float = MARGIN_LOGIT, tolerance: float | None = None
                  ) -> tuple[AlarmPolicy, list[dict]]:
    """The policy from (out-of-fold) training p sequences; also the table of candidates.

    ``tolerance``: share of training successes allowed to alarm (``floor(tolerance * n)``
    of them; default ``FA_TOLERANCE``, 0: none)."""
    tolerance = FA_TOLERANCE if tolerance is None else tolerance
    allowed = int(math.floor(tolerance * len(success_p) + 1e-9))
    rows = []
    for k in ks:
        stats = sorted((_run_stat(np.asarray(p), k) for p in success_p), reverse=True)
        top = stats[allowed] if len(stats) > allowed else 0.0
        top = max(top, 0.5)
        thr = min(THRESHOLD_CAP, max(0.5, 1 / (1 + math.exp(-(_logit(top) + margin)))))
        pol = AlarmPolicy(thr, k)
        delays = []
        for p, t in zip(failure_p, failure_times):
            j = pol.first_alarm(p)
            delays.append(t[j] - t[0] if j is not None else math.inf)
        alarmed = float(np.mean(np.isfinite(delays))) if delays else 0.0
        med = float(np.median(delays)) if delays else math.inf
        rows.append({"k": k, "threshold": thr, "alarmed": alarmed, "median_delay": med})
    best = min(rows, key=lambda r: (-round(r["alarmed"], 9), r["median_delay"], r["k"]))
    return AlarmPolicy(best["threshold"], best["k"]), rows
