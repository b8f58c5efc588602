"""The decision policy: outcomes from p_failure and novelty, thresholds fitted on the training
trials' out-of-fold scores only, the bundle's decision fields and their checks."""

from __future__ import annotations

import json
import math
import zipfile

import numpy as np
import pytest
from test_bundle import _rewrite

from rcbht_monitor.learn import training
from rcbht_monitor.learn.bundle import ModelBundleError, load_bundle
from rcbht_monitor.learn.uncertainty import (
    NOVEL,
    WEAK,
    CheckpointDecision,
    NoveltyScorer,
    TrainingView,
    alarmed,
    fit_decisions,
)
from rcbht_monitor.learn.uncertainty import summary as decision_summary
from rcbht_monitor.taxonomy import load_config


def test_outcome_from_p_and_novelty():
    d = CheckpointDecision(fail_threshold=0.9, novelty_threshold=2.0)
    assert d.decide(0.95, 1.0) == ("failure", None)
    assert d.decide(0.9, 2.0) == ("failure", None)  # at the thresholds: confident, not novel
    assert d.decide(0.7, 1.0) == ("uncertain", WEAK)
    assert d.decide(0.5, 1.0) == ("uncertain", WEAK)
    assert d.decide(0.49, 1.0) == ("success", None)
    assert d.decide(0.99, 2.1) == ("uncertain", NOVEL)  # novel outranks a high p_failure
    assert d.decide(0.01, 2.1) == ("uncertain", NOVEL)
    assert d.decide(0.01, math.nan) == ("uncertain", NOVEL)


def test_novelty_is_the_kth_neighbour_rms_distance():
    rng = np.random.default_rng(0)
    ref = rng.normal(size=(30, 4)) * [1.0, 2.0, 5.0, 0.0]  # the last feature constant
    nov = NoveltyScorer.of(ref, k=3)
    scale = np.r_[ref[:, :3].std(axis=0), 1 / np.sqrt(30)]  # the constant one floored
    np.testing.assert_allclose(nov.scale, scale, rtol=1e-12)
    x = rng.normal(size=4)
    d = np.sort(np.sqrt((((ref - x) / scale) ** 2).mean(axis=1)))
    assert nov.scores(x)[0] == pytest.approx(d[2], abs=1e-12)
    loo = nov.leave_one_out()
    for i in (0, 7, 29):  # as if held out: the others' rows and the others' scale
        others = np.delete(ref, i, axis=0)
        held_out = NoveltyScorer.of(others, k=3).scores(ref[i])[0]
        assert loo[i] == pytest.approx(held_out, abs=1e-9)
    assert nov.scores(ref[:1] + [0, 0, 0, 1.0])[0] > loo.max()  # a value never seen


def _view(success_p, failure_p, novelty=None, anytime=None):
    p = np.r_[success_p, failure_p]
    labels = np.r_[np.zeros(len(success_p), int), np.ones(len(failure_p), int)]
    nov = np.ones(len(p)) if novelty is None else np.asarray(novelty, float)
    return TrainingView(labels, np.zeros(len(p), bool) if anytime is None else anytime,
                        {"a": np.arange(len(p))}, {"a": p}, {"a": nov})


def test_thresholds_keep_the_false_alarm_budget_jointly():
    # 50 successes: 1 % allows none; the confident threshold lies above every success
    succ = np.linspace(0.01, 0.93, 50)
    fail = np.linspace(0.6, 1.0, 80)
    decisions = fit_decisions(_view(succ, fail), target=0.01)
    assert decisions["a"].fail_threshold > 0.93
    assert alarmed(_view(succ, fail), decisions)[0] == 0
    # 300 successes at 1 %: 3 may alarm, no more
    succ = np.linspace(0.01, 0.97, 300)
    view = _view(succ, fail)
    decisions = fit_decisions(view, target=0.01)
    assert alarmed(view, decisions)[0] <= 3
    assert decisions["a"].fail_threshold < np.sort(succ)[-3]  # the budget was used
    # an anytime alarm on a success spends the budget too
    view = _view(np.linspace(0.01, 0.7, 50), fail, anytime=np.r_[True, np.zeros(129, bool)])
    decisions = fit_decisions(view, target=0.01)
    assert decisions["a"].fail_threshold > 0.7  # no further success may alarm


def test_a_novel_training_success_is_not_counted_as_a_false_alarm():
    """A success whose leave-one-out novelty is above the threshold would be uncertain, so
    it does not pin the confident threshold."""
    succ = np.r_[np.linspace(0.01, 0.2, 99), 0.99]
    nov = np.r_[np.linspace(0.5, 1.0, 99), 50.0, np.ones(80)]
    view = _view(succ, np.linspace(0.85, 1.0, 80), novelty=nov)
    decisions = fit_decisions(view, target=0.01)
    assert decisions["a"].fail_threshold < 0.9 and decisions["a"].novelty_threshold < 50
    s = decision_summary(view, decisions)
    assert s["false_alarms"] == 0 and s["failures_alarmed"] == 1.0
    assert s["checkpoints"]["a"][NOVEL] == pytest.approx(1 / 180, abs=1e-6)


def test_fitting_sees_the_training_trials_only(small_set, monkeypatch):
    """train_bundle fits the thresholds on a view of exactly the trials it trains on: their
    labels, the classifiers' out-of-fold p_failure, and novelty references of their rows."""
    seen = []
    real = training.fit_decisions
    monkeypatch.setattr(training, "fit_decisions",
                        lambda view, target, **kw: seen.append(view) or real(view, target, **kw))
    train = small_set[::2]
    bundle = training.train_bundle(train, load_config("online"), seed=0, search=False,
                                   anytime=False, failure_classes=False)
    (view,) = seen
    assert len(view.labels) == len(train)
    for name, d in bundle.decisions.items():
        reaching = [e for e in train if name in e.checkpoints]
        assert len(d.raw) == len(reaching) == len(view.p[name])
        spec = bundle.spec(name)
        np.testing.assert_array_equal(
            d.raw, [spec.vector(e.checkpoints[name].encoding) for e in reaching])
    thr = bundle.meta["decision"]["thresholds"]
    assert set(thr) == set(bundle.models)


@pytest.mark.slow
def test_predict_outcomes_follow_the_thresholds(bundle, all_encoded):
    """Over every dev trial: a confident failure has p_failure at or above its checkpoint's
    threshold and is not novel; uncertain says why; success is below 0.5."""
    counts = {"success": 0, "failure": 0, "uncertain": 0}
    for e in all_encoded[::3]:
        for v in bundle.predict_trial(e, anytime=False):
            d = bundle.decisions[bundle.model_for(v["checkpoint"])].decision
            counts[v["outcome"]] += 1
            if v["outcome"] == "failure":
                assert v["p_failure"] >= d.fail_threshold and v["uncertain_reason"] is None
                assert v["novelty"] <= d.novelty_threshold
            elif v["outcome"] == "uncertain":
                assert v["uncertain_reason"] in (WEAK, NOVEL)
                assert (v["novelty"] > d.novelty_threshold) == (v["uncertain_reason"] == NOVEL)
            else:
                assert v["p_failure"] < 0.5 and v["uncertain_reason"] is None
            assert (v["verdict"] == "failure") == (v["p_failure"] >= 0.5)
    assert counts["success"] and counts["failure"], counts


@pytest.fixture(scope="module")
def small_bundle(small_set, tmp_path_factory):
    path = tmp_path_factory.mktemp("dec") / "m.npz"
    training.train_bundle(small_set, load_config("online"), seed=0, search=False,
                          anytime=False).save(path)
    return path


def test_an_old_schema_bundle_is_refused_naming_the_field(small_bundle, tmp_path):
    old = _rewrite(small_bundle, tmp_path / "old.npz",
                   meta=lambda m: m.update(format="rcbht.model/2"))
    with pytest.raises(ModelBundleError, match="rcbht.model/2.*field 'decision'"):
        load_bundle(old)


@pytest.mark.parametrize("meta, drop, message", [
    (lambda m: m["scorers"].pop("decision/end"), [], "field 'decision/end' is missing"),
    (None, ["decision/end/reference.npy"], "field 'decision/end/reference' is missing"),
    (lambda m: m["scorers"]["decision/end"].update(fail_threshold=0.3), [],
     "fail_threshold 0.3 outside"),
    (lambda m: m["scorers"]["decision/end"].update(novelty_threshold="x"), [],
     "'novelty_threshold' is 'x'"),
    (lambda m: m["scorers"]["decision/end"].update(k=0), [], "'k' is 0"),
])
def test_refuses_decision_fields_that_do_not_fit(small_bundle, tmp_path, meta, drop, message):
    with pytest.raises(ModelBundleError, match=message):
        load_bundle(_rewrite(small_bundle, tmp_path / "bad.npz", meta=meta, drop=drop))


def test_the_bundle_records_the_policy_and_its_figures(small_bundle):
    meta = json.loads(zipfile.ZipFile(small_bundle).read("meta.json"))
    dec = meta["decision"]
    assert dec["target_false_alarm"] == 0.01
    assert set(dec["thresholds"]) == set(dec["out_of_fold"]["checkpoints"])
    for thr in dec["thresholds"].values():
        assert 0.5 <= thr["fail_threshold"] <= 1 and thr["novelty_threshold"] > 0
    assert 0 <= dec["out_of_fold"]["uncertain"] <= 1


def test_prefix_novelty_is_the_kth_nearest_trial_not_row():
    from rcbht_monitor.learn.uncertainty import PrefixNovelty

    ref = np.array([[0.0, 0.0], [0.1, 0.0], [1.0, 0.0], [3.0, 0.0]])
    gate = PrefixNovelty(ref, np.array([0, 0, 1, 2]), 2, 1.0, np.ones(2))
    # trials at 0, sqrt(1/2), sqrt(9/2): the second nearest trial, not trial 0's second row
    assert gate.score([0.0, 0.0]) == pytest.approx(np.sqrt(0.5), abs=1e-6)
    assert PrefixNovelty(ref, np.array([0, 0, 1, 2]), 3, 1.0, np.ones(2)).score(
        [0.0, 0.0]) == pytest.approx(np.sqrt(4.5), abs=1e-6)
    assert not gate.novel(1.0) and gate.novel(1.000001) and gate.novel(float("nan"))


def test_prefix_novelty_fit_leaves_each_trial_out_and_weighs_trials_alike():
    from rcbht_monitor.learn.uncertainty import PREFIX_ROWS_PER_TRIAL, fit_prefix_novelty

    rng = np.random.default_rng(0)
    usual = [rng.normal(0, 1, (3, 4)) for _ in range(10)]
    odd = rng.normal(0, 1, (60, 4)) + 30  # one long trial far from the rest
    gate, loo = fit_prefix_novelty(usual + [odd, np.empty((0, 4))], k=1, quantile=0.5)
    assert np.bincount(gate.group).max() <= PREFIX_ROWS_PER_TRIAL
    assert 11 not in gate.group  # an empty trial adds no reference row
    assert len(loo[10]) == 60 and len(loo[11]) == 0
    # held out, the odd trial's rows are far (its own rows never vouch for it) ...
    assert loo[10].min() > 3 * max(s.max() for s in loo[:10])
    # ... but as one trial of eleven it does not move the median, though most rows are its
    assert gate.threshold <= max(s.max() for s in loo[:10])
    assert gate.score(odd[0]) < loo[10][0]  # in the reference, it vouches for itself
