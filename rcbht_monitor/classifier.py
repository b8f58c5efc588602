"""The per-checkpoint classifier: scaled SVM chosen by inner CV, with balanced probabilities.

``p_failure`` is a Platt sigmoid fitted on out-of-fold SVM decision values with balanced class
weights, so 0.5 sits where the balanced error is smallest; the verdict is ``p_failure >= 0.5``
and the two never disagree.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.special import expit
from sklearn.base import BaseEstimator, ClassifierMixin, clone
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import GridSearchCV, StratifiedKFold, cross_val_predict
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC, _libsvm
from sklearn.svm._base import LIBSVM_IMPL

PARAM_GRID = [
    {"svc__kernel": ["linear"], "svc__C": [0.01, 0.1, 1.0]},
    {"svc__kernel": ["rbf"], "svc__C": [1.0, 10.0, 100.0], "svc__gamma": ["scale", 0.01]},
]
INNER_FOLDS = 3
DEFAULT_PARAMS = {"svc__kernel": "linear", "svc__C": 1.0}


def scaled(scaler: StandardScaler, X: np.ndarray) -> np.ndarray:
    """``scaler.transform(X)`` of rows (a single row becomes shape (1, n)), the same
    operations without the input checks."""
    z = np.array(X, float).reshape(-1, scaler.n_features_in_)
    if scaler.with_mean:
        z -= scaler.mean_
    if scaler.with_std:
        z /= scaler.scale_
    return z


def linear_scores(model: LogisticRegression, X: np.ndarray) -> np.ndarray:
    """``model.decision_function(X)`` of a binary linear model, without the input checks."""
    return (X @ model.coef_.T + model.intercept_).reshape(-1)


def platt_p(platt: LogisticRegression, d: np.ndarray) -> np.ndarray:
    """``platt.predict_proba(d.reshape(-1, 1))[:, 1]``, the same operations without the
    input checks."""
    return expit(linear_scores(platt, np.asarray(d, float).reshape(-1, 1)))


def svm_pipeline(seed: int = 0) -> Pipeline:
    """Standardise the features, then a class-balanced SVC."""
    return Pipeline([("scale", StandardScaler()),
                     ("svc", SVC(class_weight="balanced", random_state=seed))])


def _folds(y: np.ndarray, seed: int, most: int = INNER_FOLDS) -> StratifiedKFold | None:
    smallest = int(np.bincount(y).min()) if len(np.unique(y)) == 2 else 0
    if smallest < 2:
        return None
    return StratifiedKFold(min(most, smallest), shuffle=True, random_state=seed)


class CheckpointClassifier(BaseEstimator, ClassifierMixin):
    """Binary failure classifier: inner-CV SVM + balanced Platt scaling (1 = failure).

    ``params`` fixes the SVM hyper-parameters (no search); otherwise they come from a grid
    search by inner stratified CV on the training data (``search``), or are linear C=1 when
    the training set is too small for inner CV.
    """

    def __init__(self, seed: int = 0, search: bool = True, params: dict | None = None) -> None:
        self.seed = seed
        self.search = search
        self.params = params

    def fit(self, X: np.ndarray, y: np.ndarray) -> CheckpointClassifier:
        X, y = np.asarray(X, float), np.asarray(y, int)
        if len(np.unique(y)) != 2:
            raise ValueError("a checkpoint classifier needs both successes and failures")
        folds = _folds(y, self.seed)
        base = svm_pipeline(self.seed)
        params = dict(self.params or DEFAULT_PARAMS)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if self.params is None and self.search and folds is not None and len(y) >= 10:
                grid = GridSearchCV(base, PARAM_GRID, cv=folds, scoring="balanced_accuracy")
                grid.fit(X, y)
                params = grid.best_params_
            model = clone(base).set_params(**params)
            if folds is not None:
                oof = cross_val_predict(model, X, y, cv=folds, method="decision_function")
            else:
                oof = clone(model).fit(X, y).decision_function(X)
            model.fit(X, y)
        self.params_ = params
        self.model_ = model
        self.platt_ = LogisticRegression(class_weight="balanced").fit(oof.reshape(-1, 1), y)
        self.classes_ = np.array([0, 1])
        return self

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        return self.model_.decision_function(np.asarray(X, float))

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        return self.platt_.predict_proba(self.decision_function(X).reshape(-1, 1))

    def predict(self, X: np.ndarray) -> np.ndarray:
        return (self.predict_proba(X)[:, 1] >= 0.5).astype(int)

    def p_failure(self, x: np.ndarray) -> float:
        """``predict_proba(x)[0, 1]`` of one feature row, bit for bit: the scaler, libsvm
        and the sigmoid are called directly, without scikit-learn's per-call input checks
        (the monitor runs this for every verdict)."""
        svc = self.model_.named_steps["svc"]
        if callable(svc.kernel) or svc._sparse or len(svc.classes_) != 2:
            return float(self.predict_proba(np.asarray(x, float).reshape(1, -1))[0, 1])
        z = scaled(self.model_.named_steps["scale"], x)  # float64, C order: as libsvm takes it
        d = -_svm_decision(svc, z).ravel()  # the sign BaseSVC gives binary problems
        return float(platt_p(self.platt_, d)[0])


def _svm_decision(svc: SVC, z: np.ndarray) -> np.ndarray:
    """``svc._dense_decision_function(z)`` without its input check (scikit-learn pinned; the
    bit-for-bit test in test_model.py holds it to the checked call)."""
    return _libsvm.decision_function(
        z, svc.support_, svc.support_vectors_, svc._n_support, svc._dual_coef_,
        svc._intercept_, svc._probA, svc._probB, svm_type=LIBSVM_IMPL.index(svc._impl),
        kernel=svc.kernel, degree=svc.degree, cache_size=svc.cache_size, coef0=svc.coef0,
        gamma=svc._gamma)
