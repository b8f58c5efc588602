"""Failure characterisation: predict the deviation pattern (signs of x / y / r) of a failure
from its Approach state (the thesis's future work 1), so the monitor can say *why*."""

from __future__ import annotations

from collections import Counter
from typing import TYPE_CHECKING, Any

import numpy as np
from sklearn.ensemble import ExtraTreesClassifier

from .features import count_labels, state_windows
from .taxonomy.encoder import Encoding
from .trials import parse_deviation

if TYPE_CHECKING:
    from .model import EncodedTrial

FEATURES = "approach primitive levels + segment label counts (v1)"


def approach_window(enc: Encoding) -> tuple[float, float]:
    windows = state_windows(enc)
    return windows.get("approach", next(iter(windows.values())))


def pattern_features(enc: Encoding) -> np.ndarray:
    """Per axis over Approach: duration-weighted mean level, max, min, last level and mean
    |slope| of the raw segments, then the segment label counts."""
    w0, w1 = approach_window(enc)
    out = []
    for lay in enc.axes.values():
        rows = [p for p in lay.segments if p.t_end > w0 and p.t_start < w1] or lay.segments[-1:]
        d = np.array([p.t_end - p.t_start for p in rows])
        d = d if d.sum() > 0 else np.ones_like(d)
        lev = np.array([p.avg for p in rows])
        grad = np.abs([p.gradient for p in rows])
        out += [float(d @ lev / d.sum()), max(p.max for p in rows), min(p.min for p in rows),
                rows[-1].avg, float(d @ grad / d.sum())]
    return np.concatenate([out, count_labels(enc, "segments", w0, w1).ravel()])


class FailurePatternModel:
    """Multi-class pattern classifier trained on the named failures (``XX+x..-y..+r..``)."""

    def __init__(self, classifier: ExtraTreesClassifier, counts: dict[str, int]) -> None:
        self.classifier = classifier
        self.counts = counts

    @classmethod
    def train(cls, encoded: list[EncodedTrial], seed: int = 0) -> FailurePatternModel | None:
        X, y = [], []
        for e in encoded:
            dev = parse_deviation(e.trial.name) if e.trial.outcome == "failure" else None
            if dev is None:
                continue
            X.append(pattern_features(e.checkpoints["approach"].encoding))
            y.append(dev.pattern or "XX")  # "XX": a failure with no offset recorded
        if len(set(y)) < 2:
            return None
        clf = ExtraTreesClassifier(n_estimators=60, random_state=seed, n_jobs=1)  # ~3 ms/verdict
        clf.fit(np.array(X), np.array(y))
        return cls(clf, dict(sorted(Counter(y).items())))

    def predict_features(self, x: np.ndarray) -> str:
        return str(self.classifier.predict(np.asarray(x, float).reshape(1, -1))[0])

    def predict_encoding(self, enc: Encoding) -> str:
        return self.predict_features(pattern_features(enc))

    def summary(self) -> dict[str, Any]:
        return {"features": FEATURES, "classes": self.counts}
