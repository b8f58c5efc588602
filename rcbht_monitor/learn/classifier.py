"""The per-checkpoint classifier: scaled SVM chosen by inner CV, with balanced probabilities.

``p_failure`` is a Platt sigmoid fitted on out-of-fold SVM decision values with balanced class
weights, so 0.5 sits where the balanced error is smallest; the verdict is ``p_failure >= 0.5``
and the two never disagree. The fitted model is exported as a
:class:`~rcbht_monitor.learn.scoring.SvmScorer` (``scorer_``), which computes every probability
here and in the shipped bundle.
"""

from __future__ import annotations

import warnings

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, clone
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import (
    GridSearchCV,
    StratifiedGroupKFold,
    StratifiedKFold,
    cross_val_predict,
)
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

from rcbht_monitor.learn.scoring import SvmScorer

PARAM_GRID = [
    {"svc__kernel": ["linear"], "svc__C": [0.01, 0.1, 1.0]},
    {"svc__kernel": ["rbf"], "svc__C": [1.0, 10.0, 100.0], "svc__gamma": ["scale", 0.01]},
]
INNER_FOLDS = 3
DEFAULT_PARAMS = {"svc__kernel": "linear", "svc__C": 1.0}


def svm_pipeline(seed: int = 0) -> Pipeline:
    """Standardise the features, then a class-balanced SVC."""
    return Pipeline([("scale", StandardScaler()),
                     ("svc", SVC(class_weight="balanced", random_state=seed))])


def _folds(y: np.ndarray, seed: int, most: int = INNER_FOLDS, groups: np.ndarray | None = None
           ) -> StratifiedKFold | StratifiedGroupKFold | None:
    """The inner folds: stratified, and with ``groups`` every group in one fold (the smallest
    class counted in groups, so every fold can hold one of each)."""
    if len(np.unique(y)) != 2:
        return None
    if groups is None:
        smallest = int(np.bincount(y).min())
    else:
        smallest = min(len(np.unique(groups[y == c])) for c in (0, 1))
    if smallest < 2:
        return None
    k = min(most, smallest)
    if groups is None:
        return StratifiedKFold(k, shuffle=True, random_state=seed)
    return StratifiedGroupKFold(k, shuffle=True, random_state=seed)


class CheckpointClassifier(BaseEstimator, ClassifierMixin):
    """Binary failure classifier: inner-CV SVM + balanced Platt scaling (1 = failure).

    ``oof_p_``: the out-of-fold ``p_failure`` of each training row (the Platt sigmoid of the
    inner folds' decision values; in-sample without inner CV), which the decision policy
    (:mod:`~rcbht_monitor.learn.uncertainty`) is fitted on.

    Args:
        seed: the inner folds' and the SVM's seed.
        search: the SVM hyper-parameters from a grid search by inner stratified CV on the
            training data; without it, or when the training set is too small for inner CV,
            linear C=1.
        params: fixed SVM hyper-parameters (no search).
    """

    def __init__(self, seed: int = 0, search: bool = True, params: dict | None = None) -> None:
        self.seed = seed
        self.search = search
        self.params = params

    def fit(self, X: np.ndarray, y: np.ndarray, groups: np.ndarray | None = None,
            sample_weight: np.ndarray | None = None) -> CheckpointClassifier:
        """Fit on the training rows.

        Args:
            X, y: the rows and their labels (1 = failure).
            groups: each row's group (a trial and its noisy copies:
                :mod:`~rcbht_monitor.learn.augment`), kept in one inner fold for the search
                and for the out-of-fold values the Platt sigmoid is fitted on.
            sample_weight: each row's weight in the SVM and the Platt fits (not in the
                search's score).

        Raises:
            ValueError: ``y`` does not hold both classes.
        """
        X, y = np.asarray(X, float), np.asarray(y, int)
        if len(np.unique(y)) != 2:
            raise ValueError("a checkpoint classifier needs both successes and failures")
        groups = None if groups is None else np.asarray(groups)
        fit_w = {} if sample_weight is None else {"svc__sample_weight": np.asarray(
            sample_weight, float)}
        folds = _folds(y, self.seed, groups=groups)
        base = svm_pipeline(self.seed)
        params = dict(self.params or DEFAULT_PARAMS)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if self.params is None and self.search and folds is not None and len(y) >= 10:
                grid = GridSearchCV(base, PARAM_GRID, cv=folds, scoring="balanced_accuracy")
                grid.fit(X, y, groups=groups, **fit_w)
                params = grid.best_params_
            model = clone(base).set_params(**params)
            if folds is not None:
                oof = cross_val_predict(model, X, y, groups=groups, cv=folds,
                                        method="decision_function", params=fit_w or None)
            else:
                oof = clone(model).fit(X, y, **fit_w).decision_function(X)
            model.fit(X, y, **fit_w)
        self.params_ = params
        self.model_ = model
        self.platt_ = LogisticRegression(class_weight="balanced").fit(
            oof.reshape(-1, 1), y, sample_weight=sample_weight)
        self.classes_ = np.array([0, 1])
        self.scorer_ = SvmScorer.from_sklearn(model, self.platt_)
        self.oof_p_ = self.scorer_.platt(oof)  # out-of-fold p_failure of the training rows
        return self

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        return self.model_.decision_function(np.asarray(X, float))

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """``[p_success, p_failure]`` per row, as the shipped scorer computes them."""
        p = self.scorer_.p_failure_rows(X)
        return np.c_[1 - p, p]

    def predict(self, X: np.ndarray) -> np.ndarray:
        return (self.scorer_.p_failure_rows(X) >= 0.5).astype(int)

    def p_failure(self, x: np.ndarray) -> float:
        """``p_failure`` of one feature row."""
        return self.scorer_.p_failure(x)
