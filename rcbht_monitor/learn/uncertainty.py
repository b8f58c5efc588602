"""Decisions that know their limits: per checkpoint, ``success``, ``failure`` or ``uncertain``
from ``p_failure`` and a novelty score, and how the thresholds are fitted on training trials.

**Outcome** (:meth:`CheckpointDecision.decide`): ``uncertain`` with reason ``novel-input``
when the novelty exceeds the checkpoint's novelty threshold (the classifier would
extrapolate, whatever ``p_failure`` says); else ``failure`` when ``p_failure >=
fail_threshold``; else ``uncertain`` with reason ``weak-evidence`` when ``p_failure >= 0.5``
(the classifier leans to failure, but less than the policy vouches for); else ``success``.
Only a confident ``failure`` may latch the alarm, so every confident failure has
``p_failure >= fail_threshold`` by construction.

**Novelty** (:class:`NoveltyScorer`): the root-mean-square distance from the input's feature
row to its ``k``-th nearest training trial of that checkpoint (either class), each feature in
units of its training standard deviation (:func:`novelty_scale`: floored, so a label count no
training trial had makes the input novel instead of counting for nothing). Why this and not a
Mahalanobis or one-class score: the training trials form many small clusters (SIM and REAL,
successes, 16 failure patterns of 5-30 trials), which one Gaussian ellipsoid describes
badly, and with more features (144-552) than trials a covariance needs shrinkage that the
data cannot fix; the k-th-neighbour distance needs no density model, is exact with numpy
(the training rows ship in the bundle), and ``k > 1`` keeps one stray training trial from
vouching for its neighbourhood. The RMS (distance over the square root of the feature count)
makes the scores of checkpoints with different feature counts comparable.

**Fitting** (:func:`fit_decisions`, in ``rcbht train``, on the training trials only): each
training trial's novelty is its leave-one-out score (the trial left out of the reference
rows and of the scale: what it would score held out). The confident-failure thresholds come
from the *out-of-fold* ``p_failure`` of the training trials (the inner CV the Platt sigmoid
is fitted on) and their inner-CV anytime alarms: the operator sees the union over the
checkpoints and the anytime alarm, so the thresholds are fitted jointly for a target
trial-level false-alarm rate ``target``: at most ``floor(target * n_successes)`` training
successes may raise a confident failure anywhere or an anytime alarm. At level ``r`` each
checkpoint's threshold lies just above its ``r``-th highest success ``p_failure`` that is
not novel there (``MARGIN_LOGIT`` in logit space, at least ``MIN_CONFIDENCE``, at most
``THRESHOLD_CAP``); the lowest thresholds (highest level) whose union keeps the budget win.
A success that is novel at a checkpoint would be uncertain there, so it spends no budget.
The novelty threshold of each checkpoint is the ``NOVELTY_QUANTILE`` (0.98) quantile of its
leave-one-out scores: about 2 % of inputs like the training trials are called novel, which
leaves 3 points of a 5 % uncertain budget to weak evidence. ``MIN_CONFIDENCE`` (0.8) is the
confidence a failure verdict states at least; lower gives fewer uncertain verdicts and more
false alarms on the dev data (docs/evaluation.md, "The uncertain share: other settings").
numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

OUTCOMES = ("success", "failure", "uncertain")
WEAK, NOVEL = "weak-evidence", "novel-input"
K_NEIGHBOURS = 3
NOVELTY_QUANTILE = 0.98  # of the leave-one-out scores: the novelty threshold
MIN_CONFIDENCE = 0.8  # the least confidence of a failure verdict (trade-off: docs/evaluation.md)
MARGIN_LOGIT = 0.25
THRESHOLD_CAP = 1 - 1e-6
TARGET_FALSE_ALARM = 0.01


def novelty_scale(X: np.ndarray) -> np.ndarray:
    """Per feature, the training rows' standard deviation, at least ``1 / sqrt(n)``: a
    feature constant in training (a label count no training trial had) weighs a deviation of
    one unit as if one of the ``n`` trials had shown it, instead of not at all."""
    X = np.asarray(X, float)
    return np.maximum(X.std(axis=0), 1.0 / math.sqrt(max(len(X), 1)))


@dataclass(frozen=True)
class NoveltyScorer:
    """RMS distance, in units of :func:`novelty_scale`, to the ``k``-th nearest of the
    training rows ``reference`` (raw features)."""

    reference: np.ndarray  # (n, d), raw features
    k: int
    scale: np.ndarray

    @classmethod
    def of(cls, reference: np.ndarray, k: int) -> NoveltyScorer:
        reference = np.asarray(reference, float)
        return cls(reference, k, novelty_scale(reference))

    def scores(self, X: np.ndarray) -> np.ndarray:
        """Novelty of raw feature rows ``X`` (one row may be given flat)."""
        X = np.asarray(X, float).reshape(-1, self.reference.shape[1])
        return np.array([self._kth(((self.reference - x) / self.scale) ** 2) for x in X])

    def _kth(self, sq: np.ndarray) -> float:
        d2 = sq.mean(axis=1)
        k = min(self.k, len(d2))
        return float(math.sqrt(np.partition(d2, k - 1)[k - 1])) if k else math.inf

    def leave_one_out(self) -> np.ndarray:
        """Each reference row's novelty as if it were new: against the other rows, in the
        scale they alone give (so a row alone in showing a feature scores as it would held
        out)."""
        R, n = self.reference, len(self.reference)
        s1, s2 = R.sum(axis=0), (R ** 2).sum(axis=0)
        out = np.empty(n)
        for i in range(n):
            m = max(n - 1, 1)
            var = np.maximum((s2 - R[i] ** 2) / m - ((s1 - R[i]) / m) ** 2, 0.0)
            scale = np.maximum(np.sqrt(var), 1.0 / math.sqrt(m))
            others = np.delete(R, i, axis=0)
            out[i] = self._kth(((others - R[i]) / scale) ** 2) if n > 1 else math.inf
        return out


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
                  quantile: float = NOVELTY_QUANTILE, floor: float = MIN_CONFIDENCE,
                  margin: float = MARGIN_LOGIT) -> dict[str, CheckpointDecision]:
    """Every checkpoint's thresholds for a trial-level false-alarm ``target`` (module
    docstring), from the training view alone."""
    allowed = int(math.floor(target * int((view.labels == 0).sum()) + 1e-9))
    return _thresholds(view, allowed, quantile, floor, margin)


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
    """What a bundle ships per checkpoint classifier: the training rows (raw features: the
    novelty reference), ``k`` and the thresholds."""

    novelty: NoveltyScorer
    decision: CheckpointDecision

    @classmethod
    def build(cls, raw: np.ndarray, k: int, decision: CheckpointDecision) -> DecisionScorer:
        return cls(NoveltyScorer.of(raw, k), decision)

    @property
    def raw(self) -> np.ndarray:
        return self.novelty.reference

    def decide(self, p: float, x: np.ndarray) -> tuple[str, str | None, float]:
        """``(outcome, uncertain_reason, novelty)`` for ``p_failure`` ``p`` (as published:
        rounded to 6 digits) and the raw feature row ``x``; the novelty is rounded alike."""
        novelty = round(float(self.novelty.scores(x)[0]), 6)
        outcome, reason = self.decision.decide(p, novelty)
        return outcome, reason, novelty

    def parts(self, prefix: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        params = {"kind": "knn-novelty", "k": self.novelty.k, **self.decision.to_dict()}
        return params, {f"{prefix}/reference": self.raw}

    @classmethod
    def from_parts(cls, params: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                   prefix: str, n_features: int) -> DecisionScorer:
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
        if raw.shape[1] != n_features:
            raise ValueError(f"field {name!r} has {raw.shape[1]} columns, {n_features} "
                             "expected")
        return cls.build(raw, k, CheckpointDecision.from_dict(params, prefix))


# --------------------------------------------------------------------- anytime prefixes

PREFIX_ROWS_PER_TRIAL = 5  # reference rows kept per training trial (evenly spaced)


def _spread(n: int, keep: int) -> np.ndarray:
    """``keep`` indices spread evenly over ``range(n)`` (all of them when ``n <= keep``)."""
    if n <= keep:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, keep)).astype(int))


@dataclass(frozen=True)
class PrefixNovelty:
    """Novelty of an anytime prefix row: the RMS distance, in units of
    :func:`novelty_scale`, to its ``k``-th nearest training *trial*, a trial's distance being
    that of its nearest reference row (rows of one trial are near each other, so counting
    rows would let one trial vouch for its neighbourhood). ``reference``: raw prefix feature
    rows of the training trials at or after their first contact (at most
    :data:`PREFIX_ROWS_PER_TRIAL` a trial, evenly spaced), ``group``: the training trial of
    each row (non-decreasing). ``threshold``: a row scoring above it is novel, and never
    raises the anytime alarm (:class:`~rcbht_monitor.learn.policy.ContactAlarmState`)."""

    reference: np.ndarray  # (n, d)
    group: np.ndarray  # (n,) int, non-decreasing
    k: int
    threshold: float
    scale: np.ndarray

    @classmethod
    def of(cls, reference: np.ndarray, group: np.ndarray, k: int, threshold: float
           ) -> PrefixNovelty:
        reference = np.asarray(reference, float)
        return cls(reference, np.asarray(group, np.int64), k, float(threshold),
                   novelty_scale(reference))

    @cached_property
    def starts(self) -> np.ndarray:
        """The first reference row of each trial."""
        return np.flatnonzero(np.r_[True, np.diff(self.group) != 0])

    @cached_property
    def scaled(self) -> np.ndarray:
        """The reference rows in units of the scale."""
        return self.reference / self.scale

    def score(self, x: np.ndarray) -> float:
        """Novelty of one raw prefix feature row (the online and offline path alike)."""
        z = np.asarray(x, float).ravel() / self.scale
        d2 = ((self.scaled - z) ** 2).mean(axis=1)
        per_trial = np.minimum.reduceat(d2, self.starts)
        k = min(self.k, len(per_trial))
        return round(float(math.sqrt(np.partition(per_trial, k - 1)[k - 1])), 6)

    def novel(self, novelty: float) -> bool:
        """Whether a score is novel (NaN counts as novel)."""
        return not novelty <= self.threshold

    def parts(self, prefix: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        params = {"kind": "knn-trial-novelty", "k": self.k, "threshold": self.threshold}
        return params, {f"{prefix}/reference": self.reference, f"{prefix}/group": self.group}

    @classmethod
    def from_parts(cls, params: Any, arrays: Mapping[str, np.ndarray], prefix: str,
                   n_features: int) -> PrefixNovelty:
        if not isinstance(params, Mapping) or params.get("kind") != "knn-trial-novelty":
            raise ValueError(f"field {prefix!r} is missing or not a knn-trial-novelty gate "
                             "(a bundle older than the anytime novelty gate: retrain it)")
        k, thr = params.get("k"), params.get("threshold")
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"{prefix}: parameter 'k' is {k!r}, a count >= 1 expected")
        if isinstance(thr, bool) or not isinstance(thr, (int, float)) or not thr >= 0:
            raise ValueError(f"{prefix}: parameter 'threshold' is {thr!r}, a number >= 0 "
                             "expected")
        for name in (f"{prefix}/reference", f"{prefix}/group"):
            if name not in arrays:
                raise ValueError(f"field {name!r} is missing")
        ref, group = np.asarray(arrays[f"{prefix}/reference"]), \
            np.asarray(arrays[f"{prefix}/group"])
        if ref.ndim != 2 or ref.dtype.kind != "f" or not len(ref) or \
                not np.isfinite(ref).all() or ref.shape[1] != n_features:
            raise ValueError(f"field {prefix + '/reference'!r} must be a non-empty finite "
                             f"float array of {n_features} columns")
        if group.shape != (len(ref),) or group.dtype.kind != "i" or (np.diff(group) < 0).any():
            raise ValueError(f"field {prefix + '/group'!r} must be one non-decreasing integer "
                             "per reference row")
        return cls.of(ref, group, k, float(thr))


def fit_prefix_novelty(rows: Sequence[np.ndarray], k: int = K_NEIGHBOURS,
                       quantile: float = NOVELTY_QUANTILE,
                       per_trial: int = PREFIX_ROWS_PER_TRIAL
                       ) -> tuple[PrefixNovelty, list[np.ndarray]]:
    """The anytime novelty gate from the training trials' gated prefix rows (``rows[i]``:
    the raw feature rows of trial ``i`` at or after its first contact; may be empty), and
    each training trial's leave-one-trial-out scores of all its gated rows (against the other
    trials' reference rows, in the scale they alone give: what it would score held out).
    The threshold is the ``quantile`` of those scores, each trial weighing 1 (a long trial
    counts no more than a short one)."""
    keep = [np.asarray(r, float)[_spread(len(r), per_trial)] for r in rows]
    ref = np.concatenate([r for r in keep if len(r)]) if any(len(r) for r in keep) else \
        np.empty((0, 0))
    group = np.concatenate([np.full(len(r), i) for i, r in enumerate(keep) if len(r)]) \
        if len(ref) else np.empty(0, np.int64)
    loo = [_loo_rows(ref, group, i, np.asarray(r, float), k) for i, r in enumerate(rows)]
    thr = _weighted_quantile(loo, quantile)
    return PrefixNovelty.of(ref, group, k, thr), loo


def _loo_rows(ref: np.ndarray, group: np.ndarray, i: int, X: np.ndarray, k: int
              ) -> np.ndarray:
    """Novelty of rows ``X`` of training trial ``i`` against the other trials' rows."""
    others = group != i
    if not len(X) or not others.any():
        return np.full(len(X), math.inf)
    R, g = ref[others], group[others]
    scale = novelty_scale(R)
    Rs, Xs = R / scale, X / scale
    d2 = ((Xs ** 2).sum(1)[:, None] + (Rs ** 2).sum(1)[None, :] - 2 * Xs @ Rs.T)
    d2 = np.maximum(d2, 0.0) / R.shape[1]
    starts = np.flatnonzero(np.r_[True, np.diff(g) != 0])
    per_trial = np.minimum.reduceat(d2, starts, axis=1)
    kk = min(k, per_trial.shape[1])
    return np.sqrt(np.partition(per_trial, kk - 1, axis=1)[:, kk - 1])


def _weighted_quantile(scores: Sequence[np.ndarray], q: float) -> float:
    """The ``q`` quantile of every finite score, each group's scores weighing 1 together."""
    vals, w = [], []
    for s in scores:
        s = s[np.isfinite(s)]
        if len(s):
            vals.append(s)
            w.append(np.full(len(s), 1.0 / len(s)))
    if not vals:
        return math.inf
    v, wt = np.concatenate(vals), np.concatenate(w)
    order = np.argsort(v)
    cum = np.cumsum(wt[order]) / wt.sum()
    return round(float(v[order][min(np.searchsorted(cum, q), len(v) - 1)]), 6)
