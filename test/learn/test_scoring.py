"""The numpy scorers a bundle ships compute what the scikit-learn models they were exported
from compute: SVM decision values and Platt probabilities (linear and RBF kernels), the
anytime logistic model, and the failure-pattern forest."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rcbht_monitor.features.labels import label_of
from rcbht_monitor.features.prefix import prefix_tables
from rcbht_monitor.learn.classifier import CheckpointClassifier
from rcbht_monitor.learn.pattern_model import FailurePatternModel
from rcbht_monitor.learn.prefix_model import PrefixModel
from rcbht_monitor.learn.scoring import ForestScorer, SvmScorer, sigmoid
from rcbht_monitor.learn.training import default_specs
from rcbht_monitor.taxonomy import load_task

TOL = 1e-12


def _xy(encoded, checkpoint):
    spec = default_specs(load_task().checkpoints)[checkpoint]
    rows = [(spec.vector(e.checkpoints[checkpoint].encoding), label_of(e.trial))
            for e in encoded if checkpoint in e.checkpoints]
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


def _close(got, want):
    np.testing.assert_allclose(got, want, rtol=TOL, atol=TOL)


@pytest.mark.parametrize("checkpoint", ["approach", "end"])
@pytest.mark.parametrize("params", [
    {"svc__kernel": "linear", "svc__C": 1.0},
    {"svc__kernel": "rbf", "svc__C": 10.0, "svc__gamma": "scale"},
    {"svc__kernel": "rbf", "svc__C": 100.0, "svc__gamma": 0.01},
])
@pytest.mark.slow
def test_svm_scorer_equals_scikit_learn_on_every_dev_trial(small_set, all_encoded, checkpoint,
                                                            params):
    X, y = _xy(small_set, checkpoint)
    clf = CheckpointClassifier(params=params).fit(X, y)
    X_all, _ = _xy(all_encoded, checkpoint)
    assert len(X_all) == len(all_encoded)  # every dev trial reaches approach and end
    want_d = clf.model_.decision_function(X_all)
    _close(clf.scorer_.decision(X_all), want_d)
    want_p = clf.platt_.predict_proba(want_d.reshape(-1, 1))[:, 1]
    _close(clf.scorer_.p_failure_rows(X_all), want_p)
    _close([clf.p_failure(x) for x in X_all[:20]], want_p[:20])
    assert np.array_equal(clf.predict(X_all), (want_p >= 0.5).astype(int))


def test_svm_scorer_round_trips_through_its_parts(small_set):
    X, y = _xy(small_set, "end")
    scorer = CheckpointClassifier(params={"svc__kernel": "rbf", "svc__C": 1.0}).fit(X, y).scorer_
    params, arrays = scorer.parts("m")
    again = SvmScorer.from_parts(params, arrays, "m")
    assert np.array_equal(again.decision(X), scorer.decision(X))


@pytest.mark.slow
def test_anytime_scorer_equals_scikit_learn(small_set):
    tables = prefix_tables([e.trial for e in small_set[::2]], cache_dir=None, n_jobs=1)
    model = PrefixModel(seed=0).fit(tables)
    X = np.concatenate([tb.X for tb in tables])
    want_d = model.model_.decision_function(X)
    _close(model.scorer_.model.decision(X), want_d)
    _close(model.p_failure_rows(X), model.platt_.predict_proba(want_d.reshape(-1, 1))[:, 1])
    assert model.scorer_.policy == model.policy


def _rows_near_splits(thresholds, n_features, rng, n=200):
    """Rows whose values sit on both sides of the given split thresholds (and random ones)."""
    X = rng.normal(size=(n, n_features))
    for row in X[: n // 2]:
        pick = rng.integers(len(thresholds), size=n_features)
        side = rng.choice(np.array([-np.inf, np.inf], np.float32), n_features)
        row[:] = np.nextafter(thresholds[pick], side)  # float32 neighbours of the splits
    return X


@pytest.mark.slow
def test_forest_scorer_equals_scikit_learn(small_set, all_encoded):
    """Exactly: the same class on every dev trial's pattern features and on rows placed on
    both sides of every split, and the same summed class fractions."""
    model = FailurePatternModel.train(small_set, seed=0)
    forest = model.classifier
    rng = np.random.default_rng(7)
    thresholds = np.concatenate([e.tree_.threshold[e.tree_.children_left >= 0]
                                 for e in forest.estimators_]).astype(np.float32)
    X = np.r_[[e.pattern for e in all_encoded if len(e.pattern)],
              _rows_near_splits(thresholds, forest.n_features_in_, rng)]
    want = forest.predict(X.astype(np.float32))
    assert [model.predict_features(x) for x in X] == list(want)
    sums = np.array([model.scorer_.proba_sum(x) for x in X]) / forest.n_estimators
    _close(sums, forest.predict_proba(X.astype(np.float32)))
    assert len(set(want)) > 1  # the rows reach more than one class
    params, arrays = model.scorer_.parts("p")
    again = ForestScorer.from_parts(params, arrays, "p")
    assert [again.predict(x) for x in X[:50]] == list(want[:50])


@settings(max_examples=200, deadline=None)
@given(st.floats(-800, 800))
def test_sigmoid_is_the_logistic_function(x):
    want = 1 / (1 + np.exp(-x)) if x > -700 else 0.0
    assert abs(float(sigmoid(np.array([x]))[0]) - want) <= 1e-15
