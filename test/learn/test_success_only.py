"""Success-only bundles: trained on successes alone they decide "unlike every
success", calibrated out of sample; every verdict names its decision; old readers refuse
them naming the format; the online cores give the verdicts predict gives."""

from __future__ import annotations

import json
import math
import re
import zipfile

import numpy as np
import pytest

from rcbht_monitor.features.checkpoints import EncodedTrial
from rcbht_monitor.io.synthetic import PRESS_FIT_TASK, press_fit_trial
from rcbht_monitor.io.trials import Trial
from rcbht_monitor.learn import bundle as bundle_mod
from rcbht_monitor.learn.bundle import (
    FORMAT,
    FORMAT_SUCCESS_ONLY,
    ModelBundleError,
    load_bundle,
)
from rcbht_monitor.learn.success_only import (
    MIN_SUCCESSES,
    count_columns,
    out_of_group_scores,
    rooted,
    score_scale,
    scorer,
    trial_groups,
    trial_threshold,
)
from rcbht_monitor.learn.training import FIRST_SPEC, train_bundle
from rcbht_monitor.taxonomy import load_config
from rcbht_monitor.taxonomy.task import default_task_path

from helpers.chain import Chain, deliver, publish


@pytest.fixture(scope="module")
def cfg():
    return load_config(None, default_task_path().parent / f"{PRESS_FIT_TASK}.yaml")


def _trial(kind: str, session: int, k: int) -> Trial:
    t = press_fit_trial(kind, seed=1000 * session + k)
    return Trial(f"session-{session}#{k + 1}", t.dataset, None, t.t, t.wrench,
                 t.state_entries, t.outcome, state_names=t.state_names)


@pytest.fixture(scope="module")
def trials(cfg):
    """Two sessions of 6 successes and 3 failures of the synthetic press-fit task."""
    kinds = ["success"] * 6 + ["failure"] * 3
    return {s: [EncodedTrial.of(_trial(kind, s, k), cfg) for k, kind in enumerate(kinds)]
            for s in (1, 2)}


@pytest.fixture(scope="module")
def success_only(trials, cfg):
    succ = [e for s in (1, 2) for e in trials[s] if e.trial.outcome == "success"]
    return train_bundle(succ, cfg, search=False)


def test_success_only_bundle_decides_unlike_every_success(success_only, cfg, trials, tmp_path):
    b = success_only
    assert set(b.success_only) == set(cfg.task.checkpoints) and not b.models
    assert b.anytime is None and b.failure_model is None
    assert b.meta["decision"]["kind"] == "success-only"
    assert b.meta["decision"]["groups"] == 2  # two bags of 6: each against the other
    assert b.meta["decision"]["out_of_group"] == b.meta["decision"]["successes"] == 12
    path = tmp_path / "so.npz"
    b.save(path)
    with zipfile.ZipFile(path) as zf:
        assert json.loads(zf.read("meta.json"))["format"] == FORMAT_SUCCESS_ONLY
    again = load_bundle(path, cfg.task)
    assert set(again.success_only) == set(b.success_only)
    held = [EncodedTrial.of(_trial(kind, 3, k), cfg) for k, kind in
            enumerate(["success"] * 4 + ["failure"] * 4)]
    for e in held:
        verdicts = again.predict_trial(e)
        assert {v["decision"] for v in verdicts} == {"success-only"}
        assert verdicts == b.predict_trial(e)  # saved and loaded: the same verdicts
        alarmed = any(v["outcome"] == "failure" for v in verdicts)
        assert alarmed == (e.trial.outcome == "failure"), e.trial.id
        for v in verdicts:  # p_failure >= 0.5 exactly when it leans to failure
            assert (v["p_failure"] >= 0.5) == (v["outcome"] != "success")


def test_old_reader_refuses_a_success_only_bundle_naming_the_format(success_only, tmp_path,
                                                                     monkeypatch):
    path = tmp_path / "so.npz"
    success_only.save(path)
    monkeypatch.setattr(bundle_mod, "FORMATS", (FORMAT,))  # a reader of rcbht.model/5 only
    with pytest.raises(ModelBundleError, match=re.escape(f"found {FORMAT_SUCCESS_ONLY!r}")):
        load_bundle(path)


def test_success_only_verdicts_online_equal_predict(success_only, trials, cfg):
    """The monitor core runs a success-only bundle unchanged: the same verdicts, decision
    field included, as predict."""
    for k, kind in enumerate(["success", "failure", "success"]):
        trial = _trial(kind, 3, k)  # as the sensor gives it: 1 kHz
        chain = Chain(success_only)
        deliver(chain, publish(trial, end=False))
        chain.state(cfg.task.end_states[0])
        online = [(v["checkpoint"], v["outcome"], v["p_failure"], v["novelty"], v["decision"])
                  for v in chain.verdicts]
        offline = [(v["checkpoint"], v["outcome"], v["p_failure"], v["novelty"], v["decision"])
                   for v in success_only.predict_trial(trial)]
        assert online == offline, trial.id


def test_bad_labels_say_what_is_needed(trials, cfg):
    fail = [e for e in trials[1] if e.trial.outcome == "failure"]
    succ = [e for e in trials[1] if e.trial.outcome == "success"]
    with pytest.raises(ValueError, match=f"training needs successes: got {len(fail)} failures "
                                         f"and no success.*at least {MIN_SUCCESSES}"):
        train_bundle(fail, cfg, search=False)
    with pytest.raises(ValueError, match="needs at least 3 successes; got 2"):
        train_bundle(succ[:2], cfg, search=False)


def test_every_label_counts_checkpoints_without_support_decide_success_only(trials, cfg):
    """Two failures: no checkpoint has 3 of them, so every checkpoint but ``end`` falls back
    and ``end`` is trained on 2: all decide success-only, each verdict says which decision
    made it."""
    succ = [e for s in (1, 2) for e in trials[s] if e.trial.outcome == "success"]
    fail = [e for e in trials[1] if e.trial.outcome == "failure"]
    b = train_bundle(succ + fail[:2], cfg, search=False, anytime=False)
    assert set(b.success_only) == set(cfg.task.checkpoints)
    assert "fewer than 3 failures" in b.meta["decision"]["success_only"]["why"]["end"]
    assert b.meta["decision"]["success_only"]["checkpoints"]
    kinds = {v["decision"] for e in trials[2] for v in b.predict_trial(e)}
    assert "success-only" in kinds
    assert all(k in ("supervised", "success-only") for k in kinds)


def test_groups_are_sessions_then_bags_then_trials():
    t = np.arange(3) * 0.005
    w = np.zeros((3, 6))

    def trial(name, dataset="D"):
        return Trial(name, dataset, None, t, w, [0.0], "success")

    got = trial_groups([trial("20160911-2207-A", "SIM_X"), trial("20160911-2230-B", "SIM_X"),
                        trial("run1#1"), trial("run1#2"), trial("run2#1"), trial("T7")])
    assert got[0] == got[1] and got[2] == got[3] != got[4]
    assert len(set(got)) == 4


def test_out_of_group_scores_fall_back_to_leave_one_out_for_a_dominant_group():
    from rcbht_monitor.learn.uncertainty import NoveltyScorer

    rng = np.random.default_rng(0)
    X = rng.normal(size=(10, 4))
    loo = NoveltyScorer.of(X, 1).leave_one_out()
    assert np.allclose(out_of_group_scores(X, ["a"] * 10, 1), loo)
    assert np.allclose(out_of_group_scores(X, ["a"] * 9 + ["b"], 1), loo)
    half = out_of_group_scores(X, ["a"] * 5 + ["b"] * 5, 1)  # each half against the other
    assert np.allclose(half[:5], NoveltyScorer.of(X[5:], 1).scores(X[:5]))
    assert np.allclose(half[5:], NoveltyScorer.of(X[:5], 1).scores(X[5:]))


def test_trial_threshold_prediction_bound_holds_the_rate_and_conformal_rank():
    assert trial_threshold(np.arange(5.0), 0.0) == (math.inf, math.inf)  # never alarm
    rng = np.random.default_rng(1)
    few = rng.normal(size=(4000, 21))  # 20 calibration maxima and a new success, 4000 times
    exceeded = [row[20] >= trial_threshold(row[:20], 0.02)[1] for row in few]
    plug_in = [row[20] >= row[:20].mean() + 2.0537 * row[:20].std(ddof=1) for row in few]
    assert abs(np.mean(exceeded) - 0.02) < 0.007  # the normal prediction bound: the rate
    assert np.mean(plug_in) > np.mean(exceeded)  # the plug-in tail of 20 is exceeded more
    warn, thr = trial_threshold(few[0, :20], 0.02)
    assert warn < thr
    many = rng.normal(size=2000)
    _, thr = trial_threshold(many, 0.02)
    assert np.mean(many >= thr) <= 0.02 + 1e-9


def test_counts_are_rooted_in_units_of_one_half():
    """A count's square root, whatever its mean, in units of 1/2; a signal range in units
    of its spread over the successes."""
    spec = FIRST_SPEC  # counts of the first state, then its signal ranges
    cfg = load_config("online")
    counts = count_columns(spec, cfg.axes, cfg.states)
    names = spec.names(cfg.axes, cfg.states)
    assert [n for n, c in zip(names, counts) if not c] == [f"range:{a}" for a in cfg.axes]
    X = np.array([[0.0, 4.0, 1.0], [1.0, 9.0, 3.0]])
    cols = np.array([True, True, False])
    assert np.array_equal(rooted(X, cols), [[0.0, 2.0, 1.0], [1.0, 3.0, 3.0]])
    assert np.allclose(score_scale(rooted(X, cols), cols), [0.5, 0.5, 1.0])
    # 1 -> 4 counts as far as 100 -> 121: one unit of 1/2 in square roots
    ref = rooted(np.array([[1.0, 100.0]]), np.array([True, True]))
    assert np.allclose(scorer(ref, np.array([True, True]), 1).scores(
        rooted(np.array([[4.0, 121.0]]), np.array([True, True]))), 2.0)


def test_a_bundle_of_the_earlier_success_only_score_is_refused_naming_it(success_only,
                                                                         tmp_path):
    path = tmp_path / "so.npz"
    success_only.save(path)
    old = tmp_path / "old.npz"
    with zipfile.ZipFile(path) as zf, zipfile.ZipFile(old, "w") as out:
        for item in zf.namelist():
            data = zf.read(item)
            if item == "meta.json":
                meta = json.loads(data)
                for v in meta["scorers"].values():
                    v["kind"] = "success-only-knn"
                data = json.dumps(meta).encode()
            out.writestr(item, data)
    with pytest.raises(ModelBundleError, match="success-only-knn decision .*retrain"):
        load_bundle(old)


@pytest.mark.slow
def test_first_day_walkthrough_as_written(tmp_path, capsys):
    """docs/first-day.md: the demo task's successes alone train a success-only bundle that
    predict runs on both sessions; a labels file of failures only is refused."""
    from rcbht_monitor import cli

    demo = tmp_path / "demo"
    assert cli.main(["demo-task", str(demo)]) == 0
    rows = (demo / "labels.csv").read_text().splitlines()
    (demo / "successes.csv").write_text("\n".join([rows[0]] + [r for r in rows[1:]
                                                               if ",success" in r]) + "\n")
    (demo / "failures.csv").write_text("\n".join([rows[0]] + [r for r in rows[1:]
                                                              if ",failure" in r]) + "\n")
    task = str(demo / "task.yaml")
    capsys.readouterr()
    assert cli.main(["train", "--task", task, "--labels", str(demo / "successes.csv"), "-o",
                     str(demo / "day1.npz"), "--quiet"]) == 0
    out, err = capsys.readouterr()
    assert "note: no failure labelled: a success-only bundle" in err
    assert "success-only: unlike every success" in out and "12 successes of 2" in out
    assert cli.main(["predict", "--task", task, "--model", str(demo / "day1.npz"),
                     str(demo / "bags"), "--json"]) == 0
    verdicts = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert {v["decision"] for v in verdicts} == {"success-only"}
    alarmed = {v["trial"] for v in verdicts if v["outcome"] == "failure"}
    failures = {r.split(",")[0] for r in rows[1:] if ",failure" in r}
    assert alarmed == failures  # the training successes never alarm; every failure does
    assert cli.main(["train", "--task", task, "--labels", str(demo / "failures.csv"), "-o",
                     str(demo / "x.npz"), "--quiet"]) == 2
    assert "training needs successes: got 12 failures and no success" in \
        capsys.readouterr().err


@pytest.mark.slow
def test_classifiers_with_many_labels_keep_their_checkpoints(all_encoded):
    """Two thirds of the dev trials (about 200 failures): success-only may catch a few
    training failures the classifiers miss (rotation 7 against 5, end 5 against 0 on this
    fold), which is within a count's noise; no checkpoint may switch."""
    from rcbht_monitor.evaluation.operator import stratified_splits
    from rcbht_monitor.features.labels import label_of

    y = np.array([label_of(e.trial) for e in all_encoded])
    train, _ = next(iter(stratified_splits(y, 3, 0)))
    bundle = train_bundle([all_encoded[i] for i in train], load_config("online"), 0,
                          anytime=False, n_jobs=2)
    assert not bundle.success_only, bundle.meta["decision"].get("success_only", {}).get("why")
