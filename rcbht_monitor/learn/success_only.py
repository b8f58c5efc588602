"""Success-only decisions: "unlike every success" per checkpoint, for a team that has
recorded successes only, with thresholds calibrated out of sample for a trial-level
false-alarm rate.

**Score** (:class:`SuccessOnlyDecision`): at each checkpoint, on the checkpoint's own
features (the supervised layout, :func:`~rcbht_monitor.learn.training.default_specs`), the
RMS distance to the nearest training success (:class:`~rcbht_monitor.learn.uncertainty.
NoveltyScorer`, ``k = 1``) of the *square roots* of the label counts, in units of 1/2, and
of the other features (the signal ranges) in units of their standard deviation over the
training successes (:func:`score_scale`); standardised per checkpoint as ``z = (log s -
mu) / sigma`` with ``mu``, ``sigma`` the mean and standard deviation of the log calibration
scores there. Why the roots: a taxonomy label count varies like a Poisson count (over the
successes of both the HIRO and the synthetic task its variance grows in proportion to its
mean), and the square root of a Poisson count has a standard deviation of about 1/2
whatever its mean, so every count weighs alike without a standard deviation estimated from
5-20 trials per feature (the distance between two trials' counts is then their Hellinger
distance); raw counts standardised by those estimates let the few large counts and the
labels one small sample happened not to show decide the distance. Why a nearest neighbour:
the successes of one task form a few tight clusters (one per session and robot), which it
follows without a density model or a covariance that 20 trials cannot estimate in 144-552
features; numpy scores it from the training rows the bundle ships. The log makes the
distances of checkpoints with different feature counts comparable, so that one threshold on
``z`` serves every checkpoint.

**Calibration** (:func:`fit_success_only`): each training success is scored *out of sample*
(:func:`out_of_group_scores`): against the successes of the other recording groups
(:func:`trial_groups`: the session of a dated name, else the bag, else the trial itself), in
the scale they alone give, so that near-duplicates of one session do not make the scores
optimistic -- when those are at least half of the successes, a reference near the bundle's in
size; else (one group, or one holding most successes) against all the others, leave one out.
A trial's statistic is the largest ``z`` over the checkpoints it reaches: the latched alarm
rises at the first checkpoint whose ``z`` passes the threshold, so the trial-level
false-alarm rate is that of the maximum. The failure threshold on ``z`` is the normal
*prediction bound* of the calibration maxima at the target (:func:`prediction_bound`:
``mean + t_(n-1) sd sqrt(1 + 1/n)``, which a new success exceeds at the target rate when the
maxima are normal, where the plug-in ``mean + z sd`` of 20 or fewer successes is exceeded
more often; with 20 successes a conformal rank cannot reach 2 %), raised to their
split-conformal quantile (rank ``ceil((n + 1) (1 - target))``) when at least two successes
lie above that rank (from 99 successes at 2 %); ``warn`` is the bound at 5 x the target (at
most 20 %): between the two a checkpoint is ``uncertain`` (``weak-evidence``: unlike the
successes, less than the rate vouches for).

**Verdict** (:meth:`SuccessOnlyDecision.decide`): ``failure`` at ``z >= threshold``, else
``uncertain`` at ``z >= warn``, else ``success``; ``novelty`` is the distance ``s``;
``p_failure`` is ``1 / (1 + exp(warn - z))`` -- not a probability of failure (no failure was
seen): 0.5 where the uncertain band starts, so that ``p_failure >= 0.5`` means, as for
a supervised verdict, "leans to failure". A success-only bundle has no anytime model.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rcbht_monitor.features.counts import FeatureSpec
from rcbht_monitor.features.labels import domain_of, sessions
from rcbht_monitor.io.trials import Trial
from rcbht_monitor.learn.uncertainty import WEAK, NoveltyScorer, novelty_scale

KIND = "success-only-root-knn"  # reference rows with rooted counts ('counts': which)
OLD_KINDS = ("success-only-knn",)  # raw standardised features, a plug-in normal tail
MIN_SUCCESSES = 3
K_SUCCESS = 1  # the nearest success: with 5 successes of 2 sessions, k = 3 reaches across
ROOT_SD = 0.5  # about the standard deviation of a Poisson count's square root, any mean
SIGMA_FLOOR = 0.05  # of the log scores: a checkpoint whose successes all score alike
WARN_FACTOR, WARN_CAP = 5, 0.2  # uncertain above the bound at 5 x the target (at most 20 %)
TARGET_SUCCESS_ONLY = 0.02  # the default trial-level false-alarm rate of a success-only bundle


def trial_groups(trials: Sequence[Trial]) -> list[str]:
    """Each trial's calibration group: its recording session when its name is dated
    (:func:`~rcbht_monitor.features.labels.sessions`), else its bag (``<bag>#<n>``), else
    the trial alone."""
    sess = sessions([t.name for t in trials], [domain_of(t.dataset) for t in trials])
    out = []
    for t, s in zip(trials, sess):
        if s is None and "#" in t.name:
            s = f"bag:{t.path if t.path is not None else t.dataset}:{t.name.rpartition('#')[0]}"
        out.append(s or f"trial:{t.id}")
    return out


def out_of_group_scores(X: np.ndarray, groups: Sequence[str], k: int,
                        counts: np.ndarray | None = None) -> np.ndarray:
    """Each row's score (rows in score space, :func:`rooted`; ``counts``: which columns are
    rooted counts, default none) as if it came from a new session: against the rows of the
    other groups, in the scale they alone give (:func:`score_scale`), when they are at least
    half of the rows (a reference as large as the bundle's, near enough); else -- its group
    is most of the successes, or there is one group -- against every other row (leave one
    out)."""
    X = np.asarray(X, float)
    g = np.asarray(groups)
    counts = np.zeros(X.shape[1], bool) if counts is None else np.asarray(counts, bool)
    apart = out_of_group(groups, k)
    out = np.full(len(X), math.inf)
    for i in range(len(X)):
        ref = X[(g != g[i]) if apart[i] else (np.arange(len(X)) != i)]
        if len(ref):
            out[i] = scorer(ref, counts, k).scores(X[i])[0]
    return out


def out_of_group(groups: Sequence[str], k: int) -> np.ndarray:
    """Which rows :func:`out_of_group_scores` scores against the other groups (the rest:
    leave one out)."""
    g = np.asarray(groups)
    others = np.array([(g != x).sum() for x in g.tolist()])
    return others >= max(len(g) / 2, k)


def count_columns(spec: FeatureSpec, axes: Sequence[str], states: Sequence[str]
                  ) -> np.ndarray:
    """Which features of a checkpoint's layout are label counts (``normalise`` ``count``;
    not the signal ranges)."""
    names = spec.names(axes, states)
    return np.array([spec.normalise == "count" and n.split(":")[-2] != "range"
                     for n in names], bool)


def rooted(X: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Rows in score space: the square root of the count columns (``counts``), the other
    columns as they are."""
    X = np.array(X, float, ndmin=2)
    X[:, counts] = np.sqrt(np.maximum(X[:, counts], 0.0))
    return X


def score_scale(reference: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Per feature of score space, its unit: ``ROOT_SD`` for a rooted count, else the
    reference rows' standard deviation (floored as the supervised novelty's,
    :func:`~rcbht_monitor.learn.uncertainty.novelty_scale`)."""
    return np.where(counts, ROOT_SD, novelty_scale(reference))


def scorer(reference: np.ndarray, counts: np.ndarray, k: int) -> NoveltyScorer:
    """The nearest-success distance to ``reference`` (rows in score space)."""
    reference = np.asarray(reference, float)
    return NoveltyScorer(reference, k, score_scale(reference, counts))


def _log(s: np.ndarray | float) -> np.ndarray:
    return np.log(np.maximum(np.asarray(s, float), 1e-12))


def prediction_bound(t: np.ndarray, rate: float) -> float:
    """The normal prediction bound a new value of the sample ``t`` exceeds with probability
    ``rate``: ``mean + t_(n - 1)(1 - rate) sd sqrt(1 + 1 / n)`` (exact for a normal sample,
    where the plug-in ``mean + z(1 - rate) sd`` is exceeded more often the fewer values
    estimate it); with one value, that value (no spread to go by)."""
    from scipy.stats import t as student

    n = len(t)
    if rate <= 0:
        return math.inf
    if n < 2:
        return float(t[0]) if n else math.inf
    q = float(student.ppf(1 - rate, n - 1))
    return float(t.mean()) + q * float(t.std(ddof=1)) * math.sqrt(1 + 1 / n)


def trial_threshold(maxima: np.ndarray, target: float) -> tuple[float, float]:
    """``(warn, threshold)`` on ``z`` from the calibration successes' maxima (module
    docstring): the normal prediction bound at ``target`` (:func:`prediction_bound`),
    raised to the split-conformal quantile when at least two calibration successes lie
    above its rank (a quantile that is the largest maximum would follow one stray success);
    ``warn`` the bound at ``WARN_FACTOR x target`` (at most ``WARN_CAP``)."""
    t = np.sort(np.asarray(maxima, float))
    n = len(t)
    rank = math.ceil((n + 1) * (1 - target))
    conformal = float(t[rank - 1]) if rank <= n - 1 else -math.inf
    threshold = max(conformal, prediction_bound(t, target))
    warn = prediction_bound(t, min(WARN_FACTOR * target, WARN_CAP))
    return min(warn, threshold), threshold


@dataclass(frozen=True)
class SuccessOnlyDecision:
    """One checkpoint's success-only decision: the successes' rows in score space
    (``novelty``, :func:`scorer`; ``counts``: the rooted columns), the standardisation of
    their log scores and the thresholds on ``z`` (module docstring)."""

    novelty: NoveltyScorer
    counts: np.ndarray
    mu: float
    sigma: float
    warn: float
    threshold: float

    @property
    def n_features(self) -> int:
        return int(self.novelty.reference.shape[1])

    def z(self, s: float) -> float:
        """The standardised log score of a distance ``s``."""
        return float((_log(s) - self.mu) / self.sigma) if math.isfinite(s) else math.inf

    def decide(self, x: np.ndarray) -> tuple[float, str, str | None, float]:
        """``(p_failure, outcome, uncertain_reason, novelty)`` of a raw feature row, rounded
        to 6 digits as published."""
        s = round(float(self.novelty.scores(rooted(x, self.counts))[0]), 6)
        z = self.z(s)
        if not z < self.threshold:  # NaN counts as unlike
            outcome, reason = "failure", None
        elif z >= self.warn:
            outcome, reason = "uncertain", WEAK
        else:
            outcome, reason = "success", None
        p = 1.0 / (1.0 + math.exp(min(self.warn - z, 700.0))) if z == z else 1.0
        return round(p, 6), outcome, reason, s

    def to_dict(self) -> dict[str, Any]:
        return {"kind": KIND, "k": self.novelty.k, "mu": self.mu, "sigma": self.sigma,
                "warn": self.warn, "threshold": self.threshold}

    def parts(self, prefix: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        return self.to_dict(), {f"{prefix}/reference": self.novelty.reference,
                                f"{prefix}/counts": self.counts.astype(np.int8)}

    @classmethod
    def from_parts(cls, params: Any, arrays: Mapping[str, np.ndarray], prefix: str,
                   n_features: int) -> SuccessOnlyDecision:
        """Raises ``ValueError`` naming the field that is missing or malformed."""
        kind = params.get("kind") if isinstance(params, Mapping) else None
        if kind in OLD_KINDS:
            raise ValueError(f"{prefix}: a {kind} decision (an earlier success-only score); "
                             f"this version reads {KIND}: retrain the bundle")
        if kind != KIND:
            raise ValueError(f"field {prefix!r} is missing or not a {KIND} decision")
        k = params.get("k")
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"{prefix}: parameter 'k' is {k!r}, a count >= 1 expected")
        vals = []
        for name in ("mu", "sigma", "warn", "threshold"):
            v = params.get(name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v) or \
                    (name in ("mu", "sigma") and not math.isfinite(v)):
                raise ValueError(f"{prefix}: parameter {name!r} is {v!r}, a number expected")
            vals.append(float(v))
        if vals[1] <= 0 or vals[2] > vals[3]:
            raise ValueError(f"{prefix}: sigma {vals[1]} <= 0 or warn {vals[2]} above "
                             f"threshold {vals[3]}")
        ref = np.asarray(arrays.get(f"{prefix}/reference", np.empty((0, 0))))
        if ref.ndim != 2 or ref.dtype.kind != "f" or not len(ref) or \
                not np.isfinite(ref).all() or ref.shape[1] != n_features:
            raise ValueError(f"field {prefix + '/reference'!r} must be a non-empty finite "
                             f"float array of {n_features} columns")
        counts = np.asarray(arrays.get(f"{prefix}/counts", np.empty(0)))
        if counts.shape != (n_features,) or counts.dtype.kind not in "iu" or \
                not np.isin(counts, (0, 1)).all():
            raise ValueError(f"field {prefix + '/counts'!r} must be {n_features} flags 0/1")
        counts = counts.astype(bool)
        return cls(scorer(ref, counts, k), counts, *vals)


@dataclass(frozen=True)
class Calibration:
    """The out-of-sample scores a success-only policy is fitted on: per checkpoint, the rows
    (``rows[c]``: indices of the trials reaching it) and their out-of-group distances."""

    n_trials: int
    rows: Mapping[str, np.ndarray]
    scores: Mapping[str, np.ndarray]
    groups: list[str]

    def standardised(self, c: str) -> tuple[float, float, np.ndarray]:
        """``(mu, sigma, z)`` of checkpoint ``c``'s calibration scores."""
        logs = _log(self.scores[c])
        finite = logs[np.isfinite(logs)]
        mu = float(finite.mean()) if len(finite) else 0.0
        sigma = max(float(finite.std(ddof=1)) if len(finite) > 1 else 0.0, SIGMA_FLOOR)
        return mu, sigma, (logs - mu) / sigma

    def maxima(self, checkpoints: Sequence[str] | None = None) -> np.ndarray:
        """Each trial's largest standardised score over the checkpoints it reaches (of
        ``checkpoints``, default all)."""
        out = np.full(self.n_trials, -math.inf)
        for c in checkpoints if checkpoints is not None else list(self.rows):
            z = self.standardised(c)[2]
            np.maximum.at(out, self.rows[c], z)
        return out


def calibrate(raw: Mapping[str, tuple[np.ndarray, np.ndarray]], groups: Sequence[str],
              k: int = K_SUCCESS, counts: Mapping[str, np.ndarray] | None = None
              ) -> Calibration:
    """The calibration of raw success rows ``raw[c] = (X, trial indices)`` grouped by
    ``groups`` (one per trial); ``counts[c]``: checkpoint ``c``'s count columns
    (:func:`count_columns`; default none)."""
    rows, scores = {}, {}
    for c, (X, idx) in raw.items():
        rows[c] = np.asarray(idx, int)
        cols = _counts(counts, c, X)
        scores[c] = out_of_group_scores(rooted(X, cols), [groups[i] for i in rows[c]], k,
                                        cols)
    return Calibration(len(groups), rows, scores, list(groups))


def _counts(counts: Mapping[str, np.ndarray] | None, c: str, X: np.ndarray) -> np.ndarray:
    cols = np.zeros(np.shape(X)[1], bool) if counts is None else np.asarray(counts[c], bool)
    if cols.shape != (np.shape(X)[1],):
        raise ValueError(f"{c}: {cols.shape[0]} count flags for {np.shape(X)[1]} features")
    return cols


def fit_success_only(raw: Mapping[str, tuple[np.ndarray, np.ndarray]], groups: Sequence[str],
                     target: float = TARGET_SUCCESS_ONLY, k: int = K_SUCCESS,
                     counts: Mapping[str, np.ndarray] | None = None
                     ) -> tuple[dict[str, SuccessOnlyDecision], dict[str, Any]]:
    """Every checkpoint's success-only decision from the training successes' raw rows
    (``raw[c] = (X, trial indices)``, the successes grouped by ``groups``; ``counts[c]``:
    the count columns, :func:`count_columns`) for a trial-level false-alarm rate
    ``target``, and what the bundle's metadata says about it.

    Raises:
        ValueError: fewer than :data:`MIN_SUCCESSES` successes reach a checkpoint, or the
            target is outside [0, 1).
    """
    if not 0 <= target < 1:
        raise ValueError(f"the target false-alarm rate must be in [0, 1), got {target}")
    short = {c: len(X) for c, (X, _) in raw.items() if len(X) < MIN_SUCCESSES}
    if short:
        raise ValueError(f"success-only training needs at least {MIN_SUCCESSES} successes "
                         f"reaching every checkpoint; got {short} (record more successes)")
    cal = calibrate(raw, groups, k, counts)
    maxima = cal.maxima()
    warn, thr = trial_threshold(maxima[np.isfinite(maxima)], target)
    out = {}
    for c, (X, _) in raw.items():
        mu, sigma, _ = cal.standardised(c)
        cols = _counts(counts, c, X)
        out[c] = SuccessOnlyDecision(scorer(rooted(X, cols), cols, k), cols, round(mu, 9),
                                     round(sigma, 9), round(warn, 9), round(thr, 9))
    n_groups = len(set(groups))
    meta = {"kind": "success-only", "target_false_alarm": target, "k": k,
            "score": "z = (log kNN distance, counts rooted - mu) / sigma, per checkpoint",
            "warn": round(warn, 9), "threshold": round(thr, 9),
            "groups": n_groups, "successes": len(groups),
            "out_of_group": int(out_of_group(groups, k).sum()),
            "out_of_sample": {"false_alarms": int((maxima >= thr).sum()),
                              "uncertain_trials": int(((maxima >= warn) &
                                                       (maxima < thr)).sum())}}
    return out, meta
