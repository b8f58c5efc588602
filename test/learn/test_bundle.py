"""Model bundle: train, save, load, predict; loading refuses bundles that do not fit."""

from __future__ import annotations

import io
import json
import pickle
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from rcbht_monitor import cli
from rcbht_monitor.learn.bundle import (
    FORMAT,
    FORMAT_SUCCESS_ONLY,
    ModelBundleError,
    default_model_path,
    load_bundle,
)
from rcbht_monitor.learn.training import train_bundle
from rcbht_monitor.taxonomy import load_config


@pytest.fixture(scope="module")
def bundle_file(small_set, tmp_path_factory):
    bundle = train_bundle(small_set, load_config("online"), seed=0, search=False)
    path = tmp_path_factory.mktemp("model") / "m.npz"
    bundle.save(path)
    return path


def _rewrite(src, dst, meta=None, arrays=None, drop=()):
    """A copy of bundle ``src`` with ``meta(m)`` / ``arrays(name, a) -> a`` applied and the
    members in ``drop`` left out; the payload SHA-256 is recomputed unless ``meta`` edits it."""
    from rcbht_monitor.learn.bundle import _npy, _payload_sha

    with zipfile.ZipFile(src) as zf:
        blobs = {i.filename: zf.read(i) for i in zf.infolist()}
    m = json.loads(blobs.pop("meta.json"))
    if arrays:  # the edit returns an array, or the member's raw bytes
        for name in list(blobs):
            a = arrays(name[:-4], np.load(io.BytesIO(blobs[name])))
            blobs[name] = a if isinstance(a, bytes) else _npy(a)
    for name in drop:
        blobs.pop(name)
    m["payload_sha256"] = _payload_sha(blobs)
    if meta:
        meta(m)
    with zipfile.ZipFile(dst, "w") as zf:
        zf.writestr("meta.json", json.dumps(m))
        for name, data in blobs.items():
            zf.writestr(name, data)
    return dst


@pytest.mark.slow
def test_bundle_round_trip_and_predict(small_set, bundle_file):
    bundle = load_bundle(bundle_file)
    # few failures reach insertion and mating: they decide success-only
    assert bundle.meta["format"] == (FORMAT_SUCCESS_ONLY if bundle.success_only else FORMAT)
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


def test_bundle_is_plain_arrays(bundle_file):
    """Every member is JSON or a .npy array that loads without pickle."""
    with zipfile.ZipFile(bundle_file) as zf:
        names = zf.namelist()
        assert names[0] == "meta.json" and len(names) > 10
        json.loads(zf.read("meta.json"))
        for name in names[1:]:
            assert name.endswith(".npy")
            a = np.load(zf.open(name), allow_pickle=False)
            assert a.dtype.kind in "fi", name


@pytest.mark.slow
def test_same_training_gives_the_same_file(small_set, bundle_file, tmp_path):
    again = train_bundle(small_set, load_config("online"), seed=0, search=False)
    again.save(tmp_path / "again.npz")
    assert (tmp_path / "again.npz").read_bytes() == bundle_file.read_bytes()


def test_missing_truncated_corrupt(bundle_file, tmp_path):
    with pytest.raises(ModelBundleError, match="not found"):
        load_bundle(tmp_path / "nope.npz")
    with pytest.raises(ModelBundleError, match="is a folder"):
        load_bundle(tmp_path)
    raw = bundle_file.read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ModelBundleError, match="truncated or corrupt"):
        load_bundle(tmp_path / "cut.npz")
    (tmp_path / "junk.npz").write_bytes(b"\x00" * 100)
    with pytest.raises(ModelBundleError, match="truncated or corrupt"):
        load_bundle(tmp_path / "junk.npz")
    (tmp_path / "old.joblib").write_bytes(pickle.dumps({"format": "rcbht.model/1"}))
    with pytest.raises(ModelBundleError, match="pickled bundle of an older"):
        load_bundle(tmp_path / "old.joblib")
    with zipfile.ZipFile(tmp_path / "other.npz", "w") as zf:
        zf.writestr("something.npy", b"")
    with pytest.raises(ModelBundleError, match="not an rcbht model bundle"):
        load_bundle(tmp_path / "other.npz")

    def flip(name, a):
        return a + 1e-9 if name == "checkpoint/end/dual_coef" else a
    bad = _rewrite(bundle_file, tmp_path / "flip.npz", arrays=flip,
                   meta=lambda m: m.update(payload_sha256=json.loads(
                       zipfile.ZipFile(bundle_file).read("meta.json"))["payload_sha256"]))
    with pytest.raises(ModelBundleError, match="payload SHA-256"):
        load_bundle(bad)


def test_a_pickled_array_is_refused(bundle_file, tmp_path):
    """An object array (which np.load would unpickle) is refused, not loaded."""
    def objects(name, a):
        if name != "checkpoint/end/dual_coef":
            return a
        buf = io.BytesIO()
        np.save(buf, np.array([{"any": "object"}], dtype=object), allow_pickle=True)
        return buf.getvalue()
    bad = _rewrite(bundle_file, tmp_path / "obj.npz", arrays=objects)
    with pytest.raises(ModelBundleError, match="'checkpoint/end/dual_coef' is not a plain array"):
        load_bundle(bad)


@pytest.mark.parametrize("edit, message", [
    (lambda m: m.update(format="rcbht.model/9"), "found 'rcbht.model/9'"),
    (lambda m: m.update({"taxonomy_sha256": "0" * 64}), "other taxonomy constants"),
    (lambda m: m.update({"taxonomy_profile": "nonexistent"}), "unknown taxonomy profile"),
    (lambda m: m["checkpoints"]["approach"].update({"feature_names_sha256": "x"}),
     "feature layout of checkpoint 'approach'"),
    (lambda m: m["scorers"]["checkpoint/end"].update(kernel="poly"), "kernel 'poly'"),
    (lambda m: m["scorers"]["checkpoint/end"].update(gamma="scale"), "'gamma' is 'scale'"),
    (lambda m: m["scorers"]["anytime"]["policy"].update(k=0), "'policy.k' is 0"),
    (lambda m: m["scorers"]["anytime"]["policy"].pop("threshold_later"),
     "'policy.threshold_later' is None"),
    (lambda m: m["scorers"]["anytime"].update(policy={"threshold": 0.99, "k": 1}),
     "'policy' must be of kind 'contact-state'"),
    (lambda m: m.update(format="rcbht.model/3"),
     "rcbht.model/3, whose field 'scorers.anytime.policy' is the ungated"),
    (lambda m: m.update(format="rcbht.model/4"),
     "rcbht.model/4, which has no field 'scorers.anytime.novelty'"),
    (lambda m: m["scorers"]["anytime"].pop("novelty"),
     "'anytime/novelty' is missing or not a knn-trial-novelty gate"),
    (lambda m: m["scorers"]["anytime"]["novelty"].update(threshold=-1.0),
     "anytime/novelty: parameter 'threshold' is -1.0"),
    (lambda m: m["scorers"]["anytime"]["novelty"].update(k=0),
     "anytime/novelty: parameter 'k' is 0"),
    (lambda m: m["scorers"]["anytime"].update(features="anytime-features/0"),
     "anytime-features/0"),
    (lambda m: m.pop("scorers"), "field 'scorers' is missing"),
])
def test_refuses_meta_that_does_not_fit(bundle_file, tmp_path, edit, message):
    with pytest.raises(ModelBundleError, match=message):
        load_bundle(_rewrite(bundle_file, tmp_path / "bad.npz", meta=edit))


@pytest.mark.parametrize("edit, drop, message", [
    (None, ["checkpoint/end/support_vectors.npy"],
     "field 'checkpoint/end/support_vectors' is missing"),
    (lambda n, a: a[:-1] if n == "checkpoint/end/dual_coef" else a, [],
     "'checkpoint/end/dual_coef' has .* entries"),
    (lambda n, a: a[:, :-1] if n == "checkpoint/end/support_vectors" else a, [],
     "'checkpoint/end/support_vectors' has .* columns"),
    (lambda n, a: a[:-1] if n == "checkpoint/approach/scaler/mean" else a, [],
     "checkpoint/approach/scaler/mean' has shape"),
    (lambda n, a: a * 0 if n == "anytime/scaler/scale" else a, [], "scale <= 0"),
    (None, ["anytime/novelty/group.npy"], "'anytime/novelty/group' is missing"),
    (lambda n, a: a[::-1] if n == "anytime/novelty/group" else a, [],
     "'anytime/novelty/group' must be one non-decreasing integer per reference row"),
    (lambda n, a: a[:, :-1] if n == "anytime/novelty/reference" else a, [],
     "'anytime/novelty/reference' must be a non-empty finite float array of"),
    (lambda n, a: a + 10**6 if n == "pattern/left" else a, [], "outside the node table"),
    (lambda n, a: a.astype(np.float32).astype(float) if n == "pattern/feature" else a, [],
     "'pattern/feature' has dtype float64"),
])
def test_refuses_arrays_that_do_not_fit(bundle_file, tmp_path, edit, drop, message):
    with pytest.raises(ModelBundleError, match=message):
        load_bundle(_rewrite(bundle_file, tmp_path / "bad.npz", arrays=edit, drop=drop))


def test_loads_and_predicts_without_scikit_learn(data_dir):
    """The shipped bundle loads and scores with numpy alone: scikit-learn and scipy cannot be
    imported in this process."""
    trial = data_dir / "SIM_HIRO_ONE_SA_ERROR_CHARAC" / "XX+x0.0074"
    code = f"""
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("sklearn", "scipy"):
            raise ImportError("blocked: " + name)
sys.meta_path.insert(0, Block())
from rcbht_monitor.learn.bundle import load_bundle
from rcbht_monitor.online.monitor import MonitorCore
from rcbht_monitor.io.trials import load_trial
bundle = load_bundle()
bundle.warm_up()
MonitorCore(bundle)
verdicts = bundle.predict_trial(load_trial({str(trial)!r}))
assert verdicts[-1]["verdict"] == "failure", verdicts
assert not [m for m in sys.modules if m.split(".")[0] in ("sklearn", "scipy")]
print("ok", len(verdicts))
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0 and res.stdout.startswith("ok"), res.stderr[-3000:]


def test_shipped_bundle_is_of_this_format():
    with zipfile.ZipFile(default_model_path()) as zf:
        assert json.loads(zf.read("meta.json"))["format"] == FORMAT


def test_predict_cli_json_lines(data_dir, bundle_file, capsys):
    trial = data_dir / "SIM_HIRO_ONE_SA_SUCCESS" / "20160911-2207-SideApproach-S"
    assert cli.main(["predict", "--model", str(bundle_file), "--json", str(trial)]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [v["checkpoint"] for v in lines] == ["approach", "rotation", "insertion", "mating",
                                                "end"]
    for v in lines:
        assert set(v) == {"trial", "checkpoint", "verdict", "p_failure", "failure_class",
                          "outcome", "novelty", "uncertain_reason", "decision"}
        kind = load_bundle(bundle_file).meta["checkpoints"][v["checkpoint"]].get(
            "decision", "supervised")
        assert v["decision"] == kind
        assert v["outcome"] in ("success", "failure", "uncertain")
        assert v["trial"] == "SIM_HIRO_ONE_SA_SUCCESS/20160911-2207-SideApproach-S"


def test_cli_reports_bad_model(tmp_path, capsys, data_dir):
    (tmp_path / "m.npz").write_bytes(b"garbage")
    trial = data_dir / "SIM_HIRO_ONE_SA_SUCCESS" / "20160911-2207-SideApproach-S"
    assert cli.main(["predict", "--model", str(tmp_path / "m.npz"), str(trial)]) == 2
    assert "truncated or corrupt" in capsys.readouterr().err
