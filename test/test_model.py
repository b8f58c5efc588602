"""Model bundle: train, save, load, predict; loading refuses bundles that do not fit."""

from __future__ import annotations

import io
import json

import joblib
import numpy as np
import pytest

from rcbht_monitor import cli
from rcbht_monitor.model import (
    FORMAT,
    ModelBundleError,
    encode_trials,
    load_bundle,
    train_bundle,
)
from rcbht_monitor.taxonomy import load_config
from rcbht_monitor.trials import find_trials


@pytest.fixture(scope="module")
def small_set(data_dir):
    """A few trials of each dev dataset, encoded once."""
    folders = []
    for ds, n in (("SIM_HIRO_ONE_SA_SUCCESS", 8), ("SIM_HIRO_ONE_SA_ERROR_CHARAC", 24),
                  ("REAL_HIRO_ONE_SA_SUCCESS", 4), ("REAL_HIRO_ONE_SA_ERROR_CHARAC", 4)):
        found, _ = find_trials(data_dir / ds)
        folders += found[:: max(1, len(found) // n)][:n]
    return encode_trials(folders, load_config("online"))


@pytest.fixture(scope="module")
def bundle_file(small_set, tmp_path_factory):
    bundle = train_bundle(small_set, load_config("online"), seed=0, search=False)
    path = tmp_path_factory.mktemp("model") / "m.joblib"
    bundle.save(path)
    return path


def _rewrite(src, dst, edit, meta=False):
    top = joblib.load(src)
    if meta:
        m = json.loads(top["meta_json"])
        edit(m)
        top["meta_json"] = json.dumps(m)
    else:
        edit(top)
    joblib.dump(top, dst)
    return dst


def test_bundle_round_trip_and_predict(small_set, bundle_file):
    bundle = load_bundle(bundle_file)
    assert bundle.meta["format"] == FORMAT
    assert bundle.meta["taxonomy_profile"] == "online"
    assert set(bundle.meta["checkpoints"]) == {"approach", "rotation", "insertion", "mating",
                                               "end"}
    assert len(bundle.file_sha256) == 64
    verdicts = bundle.predict_trial(small_set[0])
    assert [v["checkpoint"] for v in verdicts] == list(small_set[0].checkpoints)
    for v in verdicts:
        assert v["verdict"] == ("failure" if v["p_failure"] >= 0.5 else "success")
        assert 0.0 <= v["p_failure"] <= 1.0
    # training data is separable: the end checkpoint recovers the training labels
    wrong = [e.trial.id for e in small_set
             if bundle.predict_trial(e)[-1]["verdict"] != e.trial.outcome]
    assert not wrong


def test_training_is_deterministic(small_set, bundle_file, tmp_path):
    again = train_bundle(small_set, load_config("online"), seed=0, search=False)
    again.save(tmp_path / "again.joblib")
    assert (tmp_path / "again.joblib").read_bytes() == bundle_file.read_bytes()


def test_missing_truncated_corrupt(bundle_file, tmp_path):
    with pytest.raises(ModelBundleError, match="not found"):
        load_bundle(tmp_path / "nope.joblib")
    raw = bundle_file.read_bytes()
    (tmp_path / "cut.joblib").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ModelBundleError, match="truncated or corrupt"):
        load_bundle(tmp_path / "cut.joblib")
    (tmp_path / "junk.joblib").write_bytes(b"\x00" * 100)
    with pytest.raises(ModelBundleError, match="truncated or corrupt"):
        load_bundle(tmp_path / "junk.joblib")
    buf = io.BytesIO()
    joblib.dump({"something": "else"}, buf)
    (tmp_path / "other.joblib").write_bytes(buf.getvalue())
    with pytest.raises(ModelBundleError, match="not an rcbht model bundle"):
        load_bundle(tmp_path / "other.joblib")

    def flip(top):
        top["payload"] = top["payload"][:-1] + bytes([top["payload"][-1] ^ 1])
    with pytest.raises(ModelBundleError, match="payload SHA-256"):
        load_bundle(_rewrite(bundle_file, tmp_path / "flip.joblib", flip))


@pytest.mark.parametrize("edit, message", [
    (lambda m: m["libraries"].update({"scikit-learn": "0.19.2"}), "scikit-learn 0.19.2"),
    (lambda m: m.update({"taxonomy_sha256": "0" * 64}), "other taxonomy constants"),
    (lambda m: m.update({"taxonomy_profile": "nonexistent"}), "unknown taxonomy profile"),
    (lambda m: m["checkpoints"]["approach"].update({"feature_names_sha256": "x"}),
     "feature layout of checkpoint 'approach'"),
])
def test_refuses_bundle_that_does_not_fit(bundle_file, tmp_path, edit, message):
    with pytest.raises(ModelBundleError, match=message):
        load_bundle(_rewrite(bundle_file, tmp_path / "bad.joblib", edit, meta=True))


def test_predict_cli_json_lines(data_dir, bundle_file, capsys):
    trial = data_dir / "SIM_HIRO_ONE_SA_SUCCESS" / "20160911-2207-SideApproach-S"
    assert cli.main(["predict", "--model", str(bundle_file), "--json", str(trial)]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [v["checkpoint"] for v in lines] == ["approach", "rotation", "insertion", "mating",
                                                "end"]
    for v in lines:
        assert set(v) == {"trial", "checkpoint", "verdict", "p_failure", "failure_class"}
        assert v["trial"] == "SIM_HIRO_ONE_SA_SUCCESS/20160911-2207-SideApproach-S"


def test_cli_reports_bad_model(tmp_path, capsys, data_dir):
    (tmp_path / "m.joblib").write_bytes(b"garbage")
    trial = data_dir / "SIM_HIRO_ONE_SA_SUCCESS" / "20160911-2207-SideApproach-S"
    assert cli.main(["predict", "--model", str(tmp_path / "m.joblib"), str(trial)]) == 2
    assert "truncated or corrupt" in capsys.readouterr().err


def _rows_near_splits(thresholds, n_features, rng, n=200):
    """Rows whose values sit on both sides of the given split thresholds (and random ones)."""
    X = rng.normal(size=(n, n_features))
    for row in X[: n // 2]:
        pick = rng.integers(len(thresholds), size=n_features)
        side = rng.choice(np.array([-np.inf, np.inf], np.float32), n_features)
        row[:] = np.nextafter(thresholds[pick], side)  # float32 neighbours of the splits
    return X


def _row_to_deepest_leaf(tree, n_features, rng):
    """A float32 row that walks ``tree`` to its deepest leaf (the other features random)."""
    depth = np.zeros(tree.node_count, int)
    parent = {}
    for node in range(tree.node_count):
        for child, is_left in ((tree.children_left[node], True),
                               (tree.children_right[node], False)):
            if child >= 0:
                depth[child], parent[child] = depth[node] + 1, (node, is_left)
    lo, hi = np.full(n_features, -np.inf), np.full(n_features, np.inf)
    node = int(np.argmax(depth))
    while node in parent:  # x <= threshold goes left
        node, is_left = parent[node]
        f, thr = tree.feature[node], tree.threshold[node]
        if is_left:
            hi[f] = min(hi[f], thr)
        else:
            lo[f] = max(lo[f], thr)
    x = rng.normal(size=n_features)
    both = np.isfinite(lo) & np.isfinite(hi)
    x[both] = (lo[both] + hi[both]) / 2
    x[np.isfinite(lo) & ~both] = lo[np.isfinite(lo) & ~both] + 1
    x[np.isfinite(hi) & ~both] = hi[np.isfinite(hi) & ~both] - 1
    return x.astype(np.float32)


def test_fast_scoring_equals_scikit_learn_bit_for_bit():
    """The monitor's scoring paths skip scikit-learn's input checks; they must give its very
    numbers: SVM + Platt per checkpoint, the anytime scorer, the failure-pattern forest."""
    bundle = load_bundle()
    rng = np.random.default_rng(7)
    for name, clf in bundle.models.items():
        n = clf.model_.n_features_in_
        X = rng.normal(size=(100, n)) * rng.uniform(0, 4, n)
        got = [clf.p_failure(x) for x in X]
        want = [clf.predict_proba(x.reshape(1, -1))[0, 1] for x in X]
        assert got == want, name
    prefix = bundle.anytime
    X = rng.normal(size=(100, prefix.model_.n_features_in_))
    sk = prefix.platt_.predict_proba(prefix.model_.decision_function(X).reshape(-1, 1))[:, 1]
    assert np.array_equal(prefix.p_failure_rows(X), sk)
    assert prefix.p_failure_rows(X[3])[0] == prefix.platt_.predict_proba(
        prefix.model_.decision_function(X[3:4]).reshape(-1, 1))[0, 1]
    forest = bundle.failure_model.classifier
    thresholds = np.concatenate([e.tree_.threshold[e.tree_.children_left >= 0]
                                 for e in forest.estimators_]).astype(np.float32)
    X = _rows_near_splits(thresholds, forest.n_features_in_, rng)
    X = np.r_[X, [_row_to_deepest_leaf(e.tree_, forest.n_features_in_, rng)
                  for e in forest.estimators_]]
    want = forest.predict(X.astype(np.float32))
    assert [bundle.failure_model.predict_features(x) for x in X] == list(want)
    flat = bundle.failure_model._flat
    sums = np.array([flat.proba_sum(x) for x in X]) / forest.n_estimators
    assert np.array_equal(sums, forest.predict_proba(X.astype(np.float32)))
    assert len(set(want)) > 1  # the rows reach more than one class
