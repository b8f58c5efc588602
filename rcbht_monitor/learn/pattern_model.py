"""Failure characterisation: predict the deviation pattern (signs of x / y / r) of a failure
from its Approach state (the thesis's future work 1), so the monitor can say *why*.

The features are :mod:`rcbht_monitor.features.pattern`; the model is an extremely randomised
forest, trained here with scikit-learn and shipped as a
:class:`~rcbht_monitor.learn.scoring.ForestScorer` (numpy only).
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np
from sklearn.ensemble import ExtraTreesClassifier

from rcbht_monitor.features.checkpoints import EncodedTrial
from rcbht_monitor.features.labels import failure_class_of
from rcbht_monitor.features.pattern import FEATURES
from rcbht_monitor.learn.scoring import ForestScorer


class FailurePatternModel:
    """Multi-class pattern classifier trained on the failures of a known class (a labels
    file's ``failure_class``, else the HIRO name's pattern ``XX+x..-y..+r..``)."""

    def __init__(self, classifier: ExtraTreesClassifier, counts: dict[str, int]) -> None:
        self.classifier = classifier
        self.counts = counts
        self.scorer_ = ForestScorer.from_sklearn(classifier)

    @classmethod
    def train(cls, encoded: list[EncodedTrial], seed: int = 0) -> FailurePatternModel | None:
        """The model of the failures of a known class among ``encoded``
        (:func:`~rcbht_monitor.features.labels.failure_class_of`), or None with fewer than two
        classes."""
        X, y = [], []
        for e in encoded:
            fclass = failure_class_of(e.trial)
            if fclass is None or len(e.pattern) == 0:
                continue
            X.append(e.pattern)
            y.append(fclass)
        if len(set(y)) < 2:
            return None
        clf = ExtraTreesClassifier(n_estimators=100, random_state=seed, n_jobs=1)
        clf.fit(np.array(X), np.array(y))
        return cls(clf, dict(sorted(Counter(y).items())))

    def predict_features(self, x: np.ndarray) -> str:
        """The pattern of one feature vector, as the shipped scorer computes it."""
        return self.scorer_.predict(x)

    def summary(self) -> dict[str, Any]:
        return {"features": FEATURES, "classes": self.counts}
