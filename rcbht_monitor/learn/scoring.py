"""Fitted models as plain arrays, scored with numpy alone.

A model bundle holds no pickled estimator: training (scikit-learn) exports each fitted model
into one of the scorers below, which keep only the numbers that define it and compute the
same function with numpy. Each scorer turns into ``(params, arrays)`` -- JSON-able
parameters and named numpy arrays -- and back; :meth:`from_parts` checks every array's
presence, dtype and shape and raises :class:`ValueError` naming the field that does not fit.

- :class:`SvmScorer`: standardisation, a binary SVM decision function (linear or RBF kernel)
  and a Platt sigmoid, ``p_failure = sigmoid(a * decision + b)``;
- :class:`LogisticScorer`: standardisation, a linear decision and a Platt sigmoid (the anytime
  prefix model);
- :class:`ForestScorer`: a forest of decision trees as one node table (the failure-pattern
  model), predicting the class with the largest summed per-tree class fractions.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from rcbht_monitor.features.prefix import FEATURES_VERSION, prefix_features
from rcbht_monitor.learn.policy import ContactStatePolicy
from rcbht_monitor.learn.uncertainty import PrefixNovelty
from rcbht_monitor.taxonomy.encoder import Encoding


@dataclass(frozen=True)
class PrefixScorer:
    """What a bundle ships for anytime detection: the prefix model's scorer, the alarm policy
    (with its novelty gate: field ``novelty``, the reference rows under
    ``anytime/novelty/...``), the grid period and the taxonomy profile its features were
    computed with."""

    model: LogisticScorer
    policy: ContactStatePolicy
    eval_period: float
    profile: str

    def p_failure_rows(self, X: np.ndarray) -> np.ndarray:
        """``p_failure`` of :func:`prefix_features` rows."""
        return self.model.p_failure_rows(X)

    def p_failure(self, enc: Encoding) -> float:
        """``p_failure`` of a prefix encoding (an ``Encoder.snapshot()`` at a grid time)."""
        return float(self.p_failure_rows(prefix_features(enc))[0])

    def parts(self, prefix: str) -> tuple[dict[str, Any], Arrays]:
        params, arrays = self.model.parts(prefix)
        gate = self.policy.novelty_gate
        if gate is None:
            raise ValueError("an anytime scorer without a novelty gate cannot be saved")
        gate_params, gate_arrays = gate.parts(f"{prefix}/novelty")
        return {**params, "eval_period": self.eval_period, "profile": self.profile,
                "policy": self.policy.to_dict(), "features": FEATURES_VERSION,
                "novelty": gate_params}, {**arrays, **gate_arrays}

    @classmethod
    def from_parts(cls, params: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                   prefix: str) -> PrefixScorer:
        if params.get("features") != FEATURES_VERSION:
            raise ValueError(f"{prefix}: features {params.get('features')!r}, this version "
                             f"computes {FEATURES_VERSION!r}")
        try:
            policy = ContactStatePolicy.from_dict(params.get("policy"))
        except ValueError as exc:
            raise ValueError(f"{prefix}: {exc}") from None
        period = finite_number(params, "eval_period")
        if period <= 0:
            raise ValueError(f"{prefix}: parameter 'eval_period' must be positive")
        model = LogisticScorer.from_parts(params, arrays, prefix)
        gate = PrefixNovelty.from_parts(params.get("novelty"), arrays, f"{prefix}/novelty",
                                        model.n_features)
        return cls(model, replace(policy, novelty_gate=gate), period,
                   str(params.get("profile")))


Arrays = dict[str, np.ndarray]


KERNELS = ("linear", "rbf")


def sigmoid(x: np.ndarray) -> np.ndarray:
    """The logistic function ``1 / (1 + exp(-x))``, elementwise, without overflow."""
    x = np.asarray(x, float)
    e = np.exp(-np.abs(x))
    return np.where(x >= 0, 1.0 / (1.0 + e), e / (1.0 + e))


def _field(arrays: Mapping[str, np.ndarray], name: str, ndim: int, kind: str = "f"
           ) -> np.ndarray:
    """``arrays[name]``, checked to be an array of ``ndim`` dimensions and dtype kind
    ``kind`` ("f" float, "i" integer) with finite values."""
    if name not in arrays:
        raise ValueError(f"field {name!r} is missing")
    a = np.asarray(arrays[name])
    if a.ndim != ndim:
        raise ValueError(f"field {name!r} has {a.ndim} dimensions, {ndim} expected")
    if a.dtype.kind != kind:
        want = "float" if kind == "f" else "integer"
        raise ValueError(f"field {name!r} has dtype {a.dtype}, {want} expected")
    if kind == "f" and not np.isfinite(a).all() and name.rsplit("/", 1)[-1] != "threshold":
        raise ValueError(f"field {name!r} holds non-finite values")
    return a


def _same(name: str, got: int, want: int, what: str) -> None:
    if got != want:
        raise ValueError(f"field {name!r} has {got} {what}, {want} expected")


def finite_number(params: Mapping[str, Any], name: str) -> float:
    v = params.get(name)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise ValueError(f"parameter {name!r} is {v!r}, a finite number expected")
    return float(v)


@dataclass(frozen=True)
class Standardizer:
    """``(x - mean) / scale`` per feature (scikit-learn's StandardScaler, fitted)."""

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def from_sklearn(cls, scaler: Any) -> Standardizer:
        n = scaler.n_features_in_
        mean = scaler.mean_ if scaler.with_mean else np.zeros(n)
        scale = scaler.scale_ if scaler.with_std else np.ones(n)
        return cls(np.asarray(mean, float), np.asarray(scale, float))

    @property
    def n_features(self) -> int:
        return len(self.mean)

    def transform(self, X: np.ndarray) -> np.ndarray:
        """Rows of ``X`` (one row may be given flat) standardised, shape ``(n, n_features)``."""
        return (np.asarray(X, float).reshape(-1, self.n_features) - self.mean) / self.scale

    def arrays(self, prefix: str) -> Arrays:
        return {f"{prefix}/mean": self.mean, f"{prefix}/scale": self.scale}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], prefix: str) -> Standardizer:
        mean = _field(arrays, f"{prefix}/mean", 1)
        scale = _field(arrays, f"{prefix}/scale", 1)
        _same(f"{prefix}/scale", len(scale), len(mean), "entries (one per mean)")
        if (scale <= 0).any():
            raise ValueError(f"field {prefix + '/scale'!r} holds a scale <= 0")
        return cls(mean, scale)


@dataclass(frozen=True)
class Platt:
    """``p = sigmoid(a * d + b)`` of a decision value ``d`` (a fitted 1-D logistic model)."""

    a: float
    b: float

    @classmethod
    def from_sklearn(cls, logistic: Any) -> Platt:
        return cls(float(logistic.coef_.ravel()[0]), float(logistic.intercept_.ravel()[0]))

    def __call__(self, d: np.ndarray) -> np.ndarray:
        return sigmoid(self.a * np.asarray(d, float) + self.b)

    def params(self) -> dict[str, float]:
        return {"platt_a": self.a, "platt_b": self.b}

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> Platt:
        return cls(finite_number(params, "platt_a"), finite_number(params, "platt_b"))


@dataclass(frozen=True)
class SvmScorer:
    """A binary SVM on standardised features with Platt probabilities (1 = failure).

    ``decision(z) = sum_i dual_coef[i] * K(support_vectors[i], z) + intercept`` with the sign
    scikit-learn's ``SVC.decision_function`` gives a binary problem (positive: class 1);
    ``K`` is the dot product (``linear``) or ``exp(-gamma * |u - v|^2)`` (``rbf``).
    """

    scaler: Standardizer
    support_vectors: np.ndarray
    dual_coef: np.ndarray
    intercept: float
    kernel: str
    gamma: float
    platt: Platt

    @classmethod
    def from_sklearn(cls, pipeline: Any, platt: Any) -> SvmScorer:
        """From a fitted ``Pipeline([StandardScaler, SVC])`` of two classes and the Platt
        ``LogisticRegression`` fitted on its decision values."""
        svc = pipeline[-1]
        if svc.kernel not in KERNELS or len(svc.classes_) != 2:
            raise ValueError(f"only binary {'/'.join(KERNELS)} SVMs export; got {svc.kernel}")
        return cls(Standardizer.from_sklearn(pipeline[0]),
                   np.asarray(svc.support_vectors_, float),
                   np.asarray(svc.dual_coef_, float).ravel(),
                   float(np.ravel(svc.intercept_)[0]), str(svc.kernel),
                   float(svc._gamma) if svc.kernel == "rbf" else 0.0,
                   Platt.from_sklearn(platt))

    @property
    def n_features(self) -> int:
        return self.scaler.n_features

    def decision(self, X: np.ndarray) -> np.ndarray:
        """Decision values of the rows of ``X``."""
        z = self.scaler.transform(X)
        if self.kernel == "linear":
            k = z @ self.support_vectors.T
        else:
            d2 = ((z[:, None, :] - self.support_vectors[None, :, :]) ** 2).sum(-1)
            k = np.exp(-self.gamma * d2)
        return k @ self.dual_coef + self.intercept

    def p_failure_rows(self, X: np.ndarray) -> np.ndarray:
        return self.platt(self.decision(X))

    def p_failure(self, x: np.ndarray) -> float:
        """``p_failure`` of one feature row."""
        return float(self.p_failure_rows(x)[0])

    def parts(self, prefix: str) -> tuple[dict[str, Any], Arrays]:
        params = {"kind": "svm", "kernel": self.kernel, "gamma": self.gamma,
                  "intercept": self.intercept, **self.platt.params()}
        arrays = {**self.scaler.arrays(f"{prefix}/scaler"),
                  f"{prefix}/support_vectors": self.support_vectors,
                  f"{prefix}/dual_coef": self.dual_coef}
        return params, arrays

    @classmethod
    def from_parts(cls, params: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                   prefix: str) -> SvmScorer:
        if params.get("kind") != "svm" or params.get("kernel") not in KERNELS:
            raise ValueError(f"{prefix}: kind {params.get('kind')!r} kernel "
                             f"{params.get('kernel')!r}, an svm of kernel {KERNELS} expected")
        scaler = Standardizer.from_arrays(arrays, f"{prefix}/scaler")
        sv = _field(arrays, f"{prefix}/support_vectors", 2)
        dual = _field(arrays, f"{prefix}/dual_coef", 1)
        _same(f"{prefix}/support_vectors", sv.shape[1], scaler.n_features, "columns")
        _same(f"{prefix}/dual_coef", len(dual), len(sv), "entries (one per support vector)")
        return cls(scaler, sv, dual, finite_number(params, "intercept"), params["kernel"],
                   finite_number(params, "gamma"), Platt.from_params(params))


@dataclass(frozen=True)
class LogisticScorer:
    """A linear model on standardised features with Platt probabilities (the anytime prefix
    model): ``p_failure = platt(z @ coef + intercept)``."""

    scaler: Standardizer
    coef: np.ndarray
    intercept: float
    platt: Platt

    @classmethod
    def from_sklearn(cls, pipeline: Any, platt: Any) -> LogisticScorer:
        """From a fitted ``Pipeline([StandardScaler, LogisticRegression])`` of two classes."""
        lr = pipeline[-1]
        return cls(Standardizer.from_sklearn(pipeline[0]), np.asarray(lr.coef_, float).ravel(),
                   float(np.ravel(lr.intercept_)[0]), Platt.from_sklearn(platt))

    @property
    def n_features(self) -> int:
        return self.scaler.n_features

    def decision(self, X: np.ndarray) -> np.ndarray:
        return self.scaler.transform(X) @ self.coef + self.intercept

    def p_failure_rows(self, X: np.ndarray) -> np.ndarray:
        return self.platt(self.decision(X))

    def parts(self, prefix: str) -> tuple[dict[str, Any], Arrays]:
        params = {"kind": "logistic", "intercept": self.intercept, **self.platt.params()}
        return params, {**self.scaler.arrays(f"{prefix}/scaler"), f"{prefix}/coef": self.coef}

    @classmethod
    def from_parts(cls, params: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                   prefix: str) -> LogisticScorer:
        if params.get("kind") != "logistic":
            raise ValueError(f"{prefix}: kind {params.get('kind')!r}, logistic expected")
        scaler = Standardizer.from_arrays(arrays, f"{prefix}/scaler")
        coef = _field(arrays, f"{prefix}/coef", 1)
        _same(f"{prefix}/coef", len(coef), scaler.n_features, "entries (one per feature)")
        return cls(scaler, coef, finite_number(params, "intercept"), Platt.from_params(params))


@dataclass(frozen=True)
class ForestScorer:
    """The trees of a fitted forest classifier as one node table, walked level by level for all
    trees at once. A leaf points to itself, so extra levels keep it; a node sends ``x`` left
    when ``float32(x[feature]) <= threshold`` and a leaf holds its class fractions, as in
    scikit-learn, whose ``predict`` this equals."""

    roots: np.ndarray
    left: np.ndarray
    right: np.ndarray
    feature: np.ndarray
    threshold: np.ndarray
    value: np.ndarray
    depth: int
    classes: tuple[str, ...]
    n_features: int

    @classmethod
    def from_sklearn(cls, forest: Any) -> ForestScorer:
        trees = [e.tree_ for e in forest.estimators_]
        starts = np.cumsum([0] + [t.node_count for t in trees])
        parts: dict[str, list[np.ndarray]] = {k: [] for k in
                                              ("left", "right", "feature", "threshold", "value")}
        for start, t in zip(starts[:-1], trees):
            leaf = t.children_left < 0
            own = np.arange(t.node_count) + start
            parts["left"].append(np.where(leaf, own, t.children_left + start))
            parts["right"].append(np.where(leaf, own, t.children_right + start))
            parts["feature"].append(np.where(leaf, 0, t.feature))
            parts["threshold"].append(np.where(leaf, np.inf, t.threshold))
            v = np.asarray(t.value[:, 0, :], float)  # counts or fractions, by version
            parts["value"].append(v / v.sum(axis=1, keepdims=True))
        cat = {k: np.concatenate(v) for k, v in parts.items()}
        return cls(np.asarray(starts[:-1], np.int64), cat["left"].astype(np.int64),
                   cat["right"].astype(np.int64), cat["feature"].astype(np.int64),
                   cat["threshold"].astype(float), cat["value"],
                   int(max(t.max_depth for t in trees)),
                   tuple(str(c) for c in forest.classes_), int(forest.n_features_in_))

    def proba_sum(self, x: np.ndarray) -> np.ndarray:
        """The per-tree class fractions of one input row, summed over the trees in order."""
        x32 = np.asarray(x, float).astype(np.float32).ravel()
        nodes = self.roots
        for _ in range(self.depth):
            go_left = x32[self.feature[nodes]] <= self.threshold[nodes]
            nodes = np.where(go_left, self.left[nodes], self.right[nodes])
        return np.add.reduce(self.value[nodes], axis=0)

    def predict(self, x: np.ndarray) -> str:
        """The class of one feature row."""
        return self.classes[int(np.argmax(self.proba_sum(x)))]

    def parts(self, prefix: str) -> tuple[dict[str, Any], Arrays]:
        params = {"kind": "forest", "depth": self.depth, "classes": list(self.classes),
                  "n_features": self.n_features}
        names = ("roots", "left", "right", "feature", "threshold", "value")
        return params, {f"{prefix}/{k}": getattr(self, k) for k in names}

    @classmethod
    def from_parts(cls, params: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                   prefix: str) -> ForestScorer:
        if params.get("kind") != "forest":
            raise ValueError(f"{prefix}: kind {params.get('kind')!r}, forest expected")
        classes, depth, n_feat = params.get("classes"), params.get("depth"), \
            params.get("n_features")
        if not isinstance(classes, list) or not classes or \
                not all(isinstance(c, str) for c in classes):
            raise ValueError(f"{prefix}: parameter 'classes' must be a list of names")
        for name, v in (("depth", depth), ("n_features", n_feat)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{prefix}: parameter {name!r} is {v!r}, a count expected")
        f = {k: _field(arrays, f"{prefix}/{k}", 1, "i")
             for k in ("roots", "left", "right", "feature")}
        threshold = _field(arrays, f"{prefix}/threshold", 1)
        value = _field(arrays, f"{prefix}/value", 2)
        n = len(value)
        for k in ("left", "right", "feature"):
            _same(f"{prefix}/{k}", len(f[k]), n, "nodes")
        _same(f"{prefix}/threshold", len(threshold), n, "nodes")
        _same(f"{prefix}/value", value.shape[1], len(classes), "columns (one per class)")
        for k in ("roots", "left", "right"):
            if len(f[k]) and (f[k].min() < 0 or f[k].max() >= n):
                raise ValueError(f"field {prefix + '/' + k!r} points outside the node table")
        if len(f["feature"]) and (f["feature"].min() < 0 or f["feature"].max() >= n_feat):
            raise ValueError(f"field {prefix + '/feature'!r} names a feature >= n_features")
        return cls(f["roots"], f["left"], f["right"], f["feature"], threshold, value, depth,
                   tuple(classes), n_feat)
