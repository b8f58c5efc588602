"""Failure characterisation: predict the deviation pattern (signs of x / y / r) of a failure
from its Approach state (the thesis's future work 1), so the monitor can say *why*.

The features are the wrench just *before first contact*, where the deviation shows as a slow
drift of Fy and Mz and a shifted contact time (label-count features carry little of it; the
accuracy of these is in the ``rcbht evaluate --protocol cv`` report):

- offset removal: the mean of each axis over 0.5-1.0 s is subtracted;
- first contact ``tc``: the first sample after 2.5 s whose force deviates by more than 0.25 N
  from a straight-line fit of the force over 1.0-2.5 s;
- 10 ms bin means of the offset-removed wrench on the fixed grid 2.9-3.9 s, using only the
  samples up to ``tc - 0.02`` s (later bins hold the last value), plus ``tc``.

The grid is in seconds from the trial start and fits the HIRO side approach (contact near
3.5 s); other set-ups need their own grid. Only Approach samples are used (those before the
rotation start), so the online segmenter computes the same numbers from its own buffer.
"""

from __future__ import annotations

from collections import Counter
from typing import TYPE_CHECKING, Any

import numpy as np
from sklearn.ensemble import ExtraTreesClassifier

from .trials import parse_deviation

if TYPE_CHECKING:
    from .model import EncodedTrial

FEATURES = "pre-contact wrench, 10 ms bins on 2.9-3.9 s, + contact time (v2)"
OFFSET = (0.5, 1.0)
BASELINE = (1.0, 2.5)
CONTACT_N = 0.25
GRID = np.round(np.arange(2.9, 3.9 + 1e-9, 0.01), 6)
GAP = 0.02
N_FEATURES = 6 * (len(GRID) - 1) + 1


def contact_time(t: np.ndarray, w: np.ndarray) -> float:
    """First sample after the baseline window whose force leaves its baseline line."""
    m = (t >= BASELINE[0]) & (t <= BASELINE[1])
    if m.sum() < 2:
        return float(t[-1])
    A = np.c_[np.ones(m.sum()), t[m]]
    coef, *_ = np.linalg.lstsq(A, w[m, :3], rcond=None)
    dev = np.linalg.norm(w[:, :3] - (coef[0] + np.outer(t, coef[1])), axis=1)
    idx = np.flatnonzero((t > BASELINE[1]) & (dev > CONTACT_N))
    return float(t[idx[0]]) if len(idx) else float(t[-1])


def _bin_means(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Mean of ``y`` over each ``GRID`` bin ``[g_k, g_k+1)`` of the ascending times ``t``; an
    empty bin takes the last sample before it (the last sample past the data). Each bin is a
    contiguous slice, so this equals masking ``t`` bin by bin, bit for bit, at a fraction of
    the cost (it runs on the segmenter's path at the end of Approach)."""
    out = np.empty((len(GRID) - 1, y.shape[1]))
    starts = np.searchsorted(t, GRID, side="left")  # first sample at or after each edge
    for k in range(len(GRID) - 1):
        i0, i1 = int(starts[k]), int(starts[k + 1])
        if i1 > i0:
            out[k] = y[i0:i1].mean(0)
        else:
            out[k] = y[max(i0 - 1, 0)] if GRID[k] < t[-1] else y[-1]
    return out


def signal_features(t: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The pattern features of the Approach samples ``t`` (s from the trial start), ``w``."""
    t = np.asarray(t, float)
    w = np.asarray(w, float).reshape(len(t), 6)
    if len(t) < 2:
        return np.zeros(N_FEATURES)
    off = (t >= OFFSET[0]) & (t <= OFFSET[1])
    w0 = w - (w[off].mean(0) if off.any() else w[0])
    tc = contact_time(t, w)
    n = max(int(np.searchsorted(t, tc - GAP, side="right")), 2)
    return np.r_[_bin_means(t[:n], w0[:n]).ravel(), tc]


def pattern_or_empty(t, w) -> list[float]:
    """:func:`signal_features` as a list, or ``[]`` (no characterisation) with < 2 samples."""
    return signal_features(t, w).tolist() if len(t) >= 2 else []


class FailurePatternModel:
    """Multi-class pattern classifier trained on the named failures (``XX+x..-y..+r..``)."""

    def __init__(self, classifier: ExtraTreesClassifier, counts: dict[str, int]) -> None:
        self.classifier = classifier
        self.counts = counts
        self._flat: _FlatForest | None = None

    def __getstate__(self) -> dict[str, Any]:
        # rebuilt on first use, never pickled (the bundle's bytes stay those of `rcbht train`)
        return {k: v for k, v in self.__dict__.items() if k != "_flat"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update({"_flat": None, **state})

    @classmethod
    def train(cls, encoded: list[EncodedTrial], seed: int = 0) -> FailurePatternModel | None:
        X, y = [], []
        for e in encoded:
            dev = parse_deviation(e.trial.name) if e.trial.outcome == "failure" else None
            if dev is None or len(e.pattern) == 0:
                continue
            X.append(e.pattern)
            y.append(dev.pattern or "XX")  # "XX": a failure with no offset recorded
        if len(set(y)) < 2:
            return None
        clf = ExtraTreesClassifier(n_estimators=100, random_state=seed, n_jobs=1)
        clf.fit(np.array(X), np.array(y))
        return cls(clf, dict(sorted(Counter(y).items())))

    def predict_features(self, x: np.ndarray) -> str:
        """The pattern of one feature vector: ``classifier.predict``, bit for bit, with every
        tree walked at once (:class:`_FlatForest`, a fifteenth of the time)."""
        if self._flat is None:
            self._flat = _FlatForest(self.classifier)
        return str(self.classifier.classes_[int(np.argmax(self._flat.proba_sum(x)))])

    def summary(self) -> dict[str, Any]:
        return {"features": FEATURES, "classes": self.counts}


class _FlatForest:
    """The trees of a fitted forest as one node table, walked level by level for all trees at
    once. A leaf points to itself, so extra levels keep it; the test ``x <= threshold`` on
    float32 inputs and the class fractions summed tree by tree in order are scikit-learn's."""

    def __init__(self, forest: ExtraTreesClassifier) -> None:
        trees = [e.tree_ for e in forest.estimators_]
        starts = np.cumsum([0] + [t.node_count for t in trees])
        self.roots = starts[:-1]
        left, right, feature, threshold, value = [], [], [], [], []
        for start, t in zip(self.roots, trees):
            leaf = t.children_left < 0
            own = np.arange(t.node_count) + start
            left.append(np.where(leaf, own, t.children_left + start))
            right.append(np.where(leaf, own, t.children_right + start))
            feature.append(np.where(leaf, 0, t.feature))
            threshold.append(np.where(leaf, np.inf, t.threshold))
            value.append(t.value[:, 0, :])
        self.left, self.right = np.concatenate(left), np.concatenate(right)
        self.feature, self.threshold = np.concatenate(feature), np.concatenate(threshold)
        self.value = np.concatenate(value)
        self.depth = max(t.max_depth for t in trees)

    def proba_sum(self, x: np.ndarray) -> np.ndarray:
        """The per-tree class fractions of one input row, summed over the trees in order."""
        x32 = np.asarray(x, float).astype(np.float32).ravel()
        nodes = self.roots
        for _ in range(self.depth):
            go_left = x32[self.feature[nodes]] <= self.threshold[nodes]
            nodes = np.where(go_left, self.left[nodes], self.right[nodes])
        return np.add.reduce(self.value[nodes], axis=0)
