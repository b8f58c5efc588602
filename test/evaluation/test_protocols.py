"""The evaluation protocols and the report that the README's headline figures come from:
metrics, repeated CV without leaks, the thesis split and learning curves, the CV protocol on a
few real trials, and report.md written from its metrics."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rcbht_monitor.evaluation import protocols as ev
from rcbht_monitor.evaluation.report import write_report


def test_metrics_by_hand():
    y = np.array([0, 0, 0, 1, 1, 1, 1, 1])
    pred = np.array([0, 1, 0, 1, 1, 1, 0, 1])
    m = ev.metrics(y, pred)
    assert m["accuracy"] == pytest.approx(6 / 8)
    assert m["success_recall"] == pytest.approx(2 / 3)
    assert m["failure_recall"] == pytest.approx(4 / 5)
    assert m["balanced_accuracy"] == pytest.approx((2 / 3 + 4 / 5) / 2)
    only_failures = ev.metrics(np.ones(3, int), np.ones(3, int))
    assert np.isnan(only_failures["success_recall"]) and only_failures["balanced_accuracy"] == 1


def test_summarise_mean_sd_worst():
    s = ev.summarise([{"accuracy": 0.9}, {"accuracy": 0.7}, {"accuracy": 0.8}])["accuracy"]
    assert s["mean"] == pytest.approx(0.8) and s["worst"] == pytest.approx(0.7)
    assert s["sd"] == pytest.approx(np.std([0.9, 0.7, 0.8])) and s["n"] == 3


class _Recorder:
    """A classifier that remembers the rows it was trained on and predicts class 1."""

    seen: list[set] = []

    def __init__(self, seed: int) -> None:
        pass

    def fit(self, X, y):
        _Recorder.seen.append({int(v) for v in X[:, 0]})
        return self

    def predict(self, X):
        return np.ones(len(X), int)


def test_repeated_cv_never_tests_on_training_rows():
    y = np.array([0] * 6 + [1] * 24)
    t = ev.Task("toy", "end", np.arange(len(y), dtype=float).reshape(-1, 1), y,
                [str(i) for i in range(len(y))])
    _Recorder.seen = []
    runs = ev.repeated_cv(t, _Recorder, repeats=2, folds=5, seed=0)
    assert len(runs) == 2 and len(_Recorder.seen) == 10
    for seen in _Recorder.seen:  # each fold trains on 4/5 of the rows
        assert len(seen) == 24
    assert runs[0]["failure_recall"] == 1 and runs[0]["success_recall"] == 0
    maj = ev.majority_cv(t, repeats=1)
    assert maj[0]["accuracy"] == pytest.approx(24 / 30)


def test_thesis_split_and_learning_sizes():
    y = np.array([0] * 30 + [1] * 298)
    tr, te = ev.thesis_split(y)
    assert not set(tr) & set(te) and len(tr) + len(te) == len(y)
    assert abs((y[tr] == 0).sum() - (y[te] == 0).sum()) <= 1  # stratified
    sizes = ev.learning_sizes(y[tr])
    assert sizes[0] == 5 and sizes[-1] == len(tr)
    assert all(b > a for a, b in zip(sizes, sizes[1:]))
    order = ev._ratio_order(y, tr, np.random.default_rng(0))
    assert sorted(order) == sorted(tr)
    assert (y[order[:5]] == 0).sum() == 1  # one success per four failures


def test_cv_protocol_and_report_on_real_trials(small_set, tmp_path):
    metrics = ev.cv_protocol(small_set, repeats=1, search=False)
    sim = metrics["domains"]["SIM"]
    assert {"approach", "end"} <= set(sim)
    rows = sim["end"]["rows"]
    assert {"rcbht svm", "majority", "hlb rule", "raw-signal svm"} <= set(rows)
    assert rows["rcbht svm"]["balanced_accuracy"]["mean"] > 0.8  # the whole trial separates
    assert rows["majority"]["balanced_accuracy"]["mean"] == pytest.approx(0.5)
    assert "SIM->REAL" in metrics["domains"] and metrics["failure_pattern"]["classes"]
    data = {"trials": len(small_set), "datasets": {"some": len(small_set)},
            "profile": "online", "seed": 0}
    path = write_report({"cv": metrics, "data": data}, tmp_path / "out", "rcbht evaluate (test)")
    text = path.read_text()
    assert text.startswith("#") and "rcbht svm" in text and "majority" in text
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["cv"]["protocol"] == "cv"
