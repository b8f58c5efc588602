"""Decisions that know their limits: per checkpoint, ``success``, ``failure`` or ``uncertain``
from ``p_failure`` and a novelty score, and how the thresholds are fitted on training trials.

**Outcome** (:meth:`CheckpointDecision.decide`): ``uncertain`` with reason ``novel-input``
when the novelty exceeds the checkpoint's novelty threshold (the classifier would
extrapolate, whatever ``p_failure`` says); else ``failure`` when ``p_failure >=
fail_threshold``; else ``uncertain`` with reason ``weak-evidence`` when ``p_failure >= 0.5``
(the classifier leans to failure, but less than the policy vouches for); else ``success``.
Only a confident ``failure`` may latch the alarm, so every confident failure has
``p_failure >= fail_threshold`` by construction.

**Novelty** (:class:`NoveltyScorer`): the root-mean-square distance, in the checkpoint's
standardised feature space (its SVM's scaler), from the input to its ``k``-th nearest
training trial of that checkpoint, either class. Why this and not a Mahalanobis or one-class
score: the training trials form many small clusters (SIM and REAL, successes, 16 failure
patterns of 5-30 trials), which one Gaussian ellipsoid describes badly, and with more
features (144-576) than trials a covariance needs shrinkage that the data cannot fix; the
k-th-neighbour distance needs no density model, is exact with numpy (the training rows ship
in the bundle), and ``k > 1`` keeps one stray training trial from vouching for its
neighbourhood. The RMS (distance over the square root of the feature count) makes the scores
of checkpoints with different feature counts comparable.

**Fitting** (:func:`fit_decisions`, in ``rcbht train``, training trials only): each
training trial's novelty is its leave-one-out score (itself left out of the reference set);
the novelty threshold is the ``NOVELTY_QUANTILE`` quantile of those times ``NOVELTY_MARGIN``.
The confident-failure thresholds come from the *out-of-fold* ``p_failure`` of the training
trials (the inner CV the Platt sigmoid is fitted on) and the inner-CV anytime alarms: the
operator sees the union over checkpoints, so the thresholds are fitted jointly for a target
trial-level false-alarm rate ``target`` (``floor(target * n_successes)`` training successes
may raise a confident failure or anytime alarm anywhere). At level ``r`` each checkpoint's
threshold is just above the ``r``-th highest success ``p_failure`` that is not novel there
(``MARGIN_LOGIT`` in logit space, floor 0.5, cap ``THRESHOLD_CAP``); the largest level whose
union stays within the budget wins (0: every such success below). numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

OUTCOMES = ("success", "failure", "uncertain")
WEAK, NOVEL = "weak-evidence", "novel-input"
K_NEIGHBOURS = 3
NOVELTY_QUANTILES = (0.97, 0.98, 0.99, 0.995)
MIN_CONFIDENCE = 0.8
MARGIN_LOGIT = 0.25
THRESHOLD_CAP = 1 - 1e-6
TARGET_FALSE_ALARM = 0.01


@dataclass(frozen=True)
class NoveltyScorer:
    """RMS distance to the ``k``-th nearest of the standardised training rows ``reference``."""

    reference: np.ndarray  # (n, d), standardised
    k: int

    def scores(self, Z: np.ndarray) -> np.ndarray:
        """Novelty of standardised rows ``Z`` (one row may be given flat)."""
        Z = np.asarray(Z, float).reshape(-1, self.reference.shape[1])
        return np.array([self._one(z, np.ones(len(self.reference), bool)) for z in Z])

    def _one(self, z: np.ndarray, keep: np.ndarray) -> float:
        d2 = ((self.reference[keep] - z) ** 2).mean(axis=1)
        k = min(self.k, len(d2))
        if k == 0:
            return math.inf
        return float(math.sqrt(np.partition(d2, k - 1)[k - 1]))

    def leave_one_out(self, groups: Sequence[int] | None = None) -> np.ndarray:
        """Each reference row's novelty against the others (``groups``: the rows of its group
        left out too)."""
        g = np.arange(len(self.reference)) if groups is None else np.asarray(groups)
        return np.array([self._one(z, g != g[i]) for i, z in enumerate(self.reference)])


@dataclass(frozen=True)
class CheckpointDecision:
    """One checkpoint's thresholds: confident failure at ``p_failure >= fail_threshold``,
    novel input above ``novelty_threshold`` (see the module docstring)."""

    fail_threshold: float
    novelty_threshold: float

    def decide(self, p: float, novelty: float) -> tuple[str, str | None]:
        """``(outcome, uncertain_reason)``; the reason is None unless uncertain."""
        if not novelty <= self.novelty_threshold:  # NaN counts as novel
            return "uncertain", NOVEL
        if p >= self.fail_threshold:
            return "failure", None
        if p >= 0.5:
            return "uncertain", WEAK
        return "success", None

    def to_dict(self) -> dict[str, float]:
        return {"fail_threshold": self.fail_threshold,
                "novelty_threshold": self.novelty_threshold}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str) -> CheckpointDecision:
        vals = []
        for name in ("fail_threshold", "novelty_threshold"):
            v = d.get(name) if isinstance(d, Mapping) else None
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{where}: parameter {name!r} is {v!r}, a finite number "
                                 "expected")
            vals.append(float(v))
        if not 0.5 <= vals[0] <= 1.0 or vals[1] < 0:
            raise ValueError(f"{where}: fail_threshold {vals[0]} outside [0.5, 1] or "
                             f"novelty_threshold {vals[1]} < 0")
        return cls(*vals)


def _logit(p: float) -> float:
    p = min(max(p, 1e-12), 1 - 1e-12)
    return math.log(p / (1 - p))


def _above(p: float, floor: float, margin: float) -> float:
    """A threshold just above ``p``: ``margin`` in logit space, at least ``floor``, cap."""
    return min(THRESHOLD_CAP, max(floor, 1 / (1 + math.exp(-(_logit(max(p, 0.5)) + margin)))))


@dataclass(frozen=True)
class TrainingView:
    """What the thresholds are fitted on: per checkpoint, for the training trials reaching it
    (``rows[c]``: their indices among ``labels``), the out-of-fold ``p_failure`` and the
    leave-one-out novelty; per trial its label (1 = failure) and whether its inner-CV anytime
    alarm fired."""

    labels: np.ndarray
    anytime: np.ndarray
    rows: Mapping[str, np.ndarray]
    p: Mapping[str, np.ndarray]
    novelty: Mapping[str, np.ndarray]


def novelty_threshold(loo: np.ndarray, quantile: float) -> float:
    """The novelty threshold of one checkpoint from its leave-one-out scores."""
    finite = loo[np.isfinite(loo)]
    return round(float(np.quantile(finite, quantile)), 6) if len(finite) else math.inf


def fit_decisions(view: TrainingView, target: float = TARGET_FALSE_ALARM,
                  quantiles: Sequence[float] = NOVELTY_QUANTILES,
                  floor: float = MIN_CONFIDENCE, margin: float = MARGIN_LOGIT
                  ) -> tuple[dict[str, CheckpointDecision], float]:
    """Every checkpoint's thresholds for a trial-level false-alarm ``target`` (module
    docstring), from the training view alone: for each novelty quantile the confident-failure
    thresholds (:func:`_thresholds`); the quantile whose policy keeps within the budget with
    the fewest uncertain outcomes wins (ties: more failures alarmed, then the higher
    quantile). Returns the thresholds and the chosen quantile."""
    allowed = int(math.floor(target * int((view.labels == 0).sum()) + 1e-9))
    best, best_q, best_key = {}, math.nan, None
    for q in quantiles:
        decisions = _thresholds(view, allowed, q, floor, margin)
        s = summary(view, decisions)
        key = (s["false_alarms"] > allowed, s["uncertain"], -s["failures_alarmed"], -q)
        if best_key is None or key < best_key:
            best, best_q, best_key = decisions, q, key
    return best, best_q


def _thresholds(view: TrainingView, allowed: int, quantile: float, floor: float,
                margin: float) -> dict[str, CheckpointDecision]:
    """The novelty thresholds at ``quantile`` and the lowest confident-failure thresholds
    (the highest level ``r``) whose union alarms at most ``allowed`` training successes."""
    nov = {c: novelty_threshold(view.novelty[c], quantile) for c in view.p}
    ranked = {}
    for c in view.p:  # success p_failure where not novel, highest first
        ok = (view.labels[view.rows[c]] == 0) & (view.novelty[c] <= nov[c])
        ranked[c] = np.sort(view.p[c][ok])[::-1]
    best: dict[str, CheckpointDecision] = {}
    for r in range(max([len(v) for v in ranked.values()] + [0]) + 1):
        decisions = {c: CheckpointDecision(_above(float(v[r]) if len(v) > r else 0.0, floor,
                                                  margin), nov[c])
                     for c, v in ranked.items()}
        if best and alarmed(view, decisions)[0] > allowed:
            break
        best = decisions
        if all(len(v) <= r or v[r] < floor for v in ranked.values()):
            break  # every threshold at its floor: lower levels change nothing
    return best


def outcomes(view: TrainingView, decisions: Mapping[str, CheckpointDecision]
             ) -> dict[str, list[str]]:
    """Per checkpoint, the outcome of each training trial reaching it."""
    return {c: [decisions[c].decide(float(p), float(n))[0]
                for p, n in zip(view.p[c], view.novelty[c])] for c in view.p}


def alarmed(view: TrainingView, decisions: Mapping[str, CheckpointDecision]
            ) -> tuple[int, int]:
    """``(successes, failures)`` among the training trials whose latched alarm rises: a
    confident failure at any checkpoint, or the anytime alarm."""
    hit = view.anytime.astype(bool).copy()
    for c, outs in outcomes(view, decisions).items():
        hit[view.rows[c][np.array([o == "failure" for o in outs], bool)]] = True
    return int(hit[view.labels == 0].sum()), int(hit[view.labels == 1].sum())


def summary(view: TrainingView, decisions: Mapping[str, CheckpointDecision]
            ) -> dict[str, Any]:
    """The fitted policy's out-of-fold figures on the training trials: per checkpoint the
    share of uncertain outcomes (and by reason), and the trial-level false-alarm and
    failures-alarmed rates."""
    per = {}
    for c, outs in outcomes(view, decisions).items():
        reasons = [decisions[c].decide(float(p), float(n))[1]
                   for p, n in zip(view.p[c], view.novelty[c])]
        n = max(len(outs), 1)
        per[c] = {"n": len(outs), "uncertain": round(outs.count("uncertain") / n, 6),
                  WEAK: round(reasons.count(WEAK) / n, 6),
                  NOVEL: round(reasons.count(NOVEL) / n, 6)}
    fa, hit = alarmed(view, decisions)
    n_succ, n_fail = int((view.labels == 0).sum()), int((view.labels == 1).sum())
    total = sum(v["n"] for v in per.values())
    unc = sum(v["uncertain"] * v["n"] for v in per.values())
    return {"checkpoints": per, "uncertain": round(unc / max(total, 1), 6),
            "false_alarm": round(fa / max(n_succ, 1), 6), "false_alarms": fa,
            "successes": n_succ, "failures_alarmed": round(hit / max(n_fail, 1), 6),
            "failures": n_fail}


@dataclass(frozen=True)
class DecisionScorer:
    """What a bundle ships per checkpoint classifier: the training rows (raw features, scaled
    by the classifier's scaler for the novelty), ``k`` and the thresholds."""

    raw: np.ndarray
    novelty: NoveltyScorer
    decision: CheckpointDecision

    @classmethod
    def build(cls, raw: np.ndarray, scaler: Any, k: int, decision: CheckpointDecision
              ) -> DecisionScorer:
        raw = np.asarray(raw, float)
        return cls(raw, NoveltyScorer(scaler.transform(raw), k), decision)

    def decide(self, p: float, z: np.ndarray) -> tuple[str, str | None, float]:
        """``(outcome, uncertain_reason, novelty)`` for ``p_failure`` ``p`` (as published:
        rounded to 6 digits) and the standardised row ``z``."""
        novelty = round(float(self.novelty.scores(z)[0]), 6)
        outcome, reason = self.decision.decide(p, novelty)
        return outcome, reason, novelty

    def parts(self, prefix: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        params = {"kind": "knn-novelty", "k": self.novelty.k, **self.decision.to_dict()}
        return params, {f"{prefix}/reference": self.raw}

    @classmethod
    def from_parts(cls, params: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                   prefix: str, scaler: Any) -> DecisionScorer:
        if not isinstance(params, Mapping) or params.get("kind") != "knn-novelty":
            raise ValueError(f"field {prefix!r} is missing or not a knn-novelty decision "
                             "(a bundle older than the uncertain outcome: retrain it)")
        k = params.get("k")
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"{prefix}: parameter 'k' is {k!r}, a count >= 1 expected")
        name = f"{prefix}/reference"
        if name not in arrays:
            raise ValueError(f"field {name!r} is missing")
        raw = np.asarray(arrays[name])
        if raw.ndim != 2 or raw.dtype.kind != "f" or not np.isfinite(raw).all() or not len(raw):
            raise ValueError(f"field {name!r} must be a non-empty 2-D finite float array")
        if raw.shape[1] != scaler.n_features:
            raise ValueError(f"field {name!r} has {raw.shape[1]} columns, "
                             f"{scaler.n_features} expected")
        return cls.build(raw, scaler, k, CheckpointDecision.from_dict(params, prefix))
