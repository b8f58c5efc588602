"""The shipped default bundle loads, and `make model` regenerates it: the same verdicts and
p_failure within 1e-9 on every dev trial (not the same bytes: another CPU's BLAS takes other
paths, which moves the last bits of the fitted numbers)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rcbht_monitor.features.checkpoints import checkpoint_summary
from rcbht_monitor.learn.bundle import default_model_path, load_bundle

pytestmark = pytest.mark.slow  # make test-fast leaves it to make test


TOL = 1e-9
ROOT = Path(__file__).resolve().parents[2]


def test_default_bundle_loads_and_describes_itself():
    bundle = load_bundle()
    assert bundle.path == str(default_model_path())
    assert bundle.profile == "online"
    assert bundle.meta["training"]["trials"] == 374
    assert bundle.meta["training"]["seed"] == 0
    assert bundle.anytime is not None and bundle.failure_model is not None
    assert set(bundle.decisions) == set(bundle.models)
    assert bundle.meta["format"] == "rcbht.model/5"
    pol = bundle.anytime.policy  # the contact-gated policy, a threshold per state
    assert bundle.meta["anytime"]["policy"] == pol.to_dict()
    assert pol.to_dict()["gate"] == "contact" and 0.5 <= pol.first <= 1 and 0.5 <= pol.later <= 1
    gate = pol.novelty_gate  # its novelty gate: at most 5 rows of each trial scored after contact
    assert gate is not None and gate.threshold > 0 and gate.k == 3
    assert np.bincount(gate.group).max() <= 5 and len(set(gate.group.tolist())) >= 290


def test_default_policy_meets_its_targets_out_of_fold():
    """The shipped policy's out-of-fold figures on its training trials (what `rcbht train`
    printed): at most 5 % of checkpoints uncertain, no more false alarms than the 1 % target
    allows, at least 99 % of the failures alarmed by their end."""
    dec = load_bundle().meta["decision"]
    oof = dec["out_of_fold"]
    assert dec["target_false_alarm"] == 0.01
    assert oof["uncertain"] <= 0.05
    assert oof["false_alarms"] <= int(0.01 * oof["successes"])
    assert oof["failures_alarmed"] >= 0.99
    for thr in dec["thresholds"].values():
        assert thr["fail_threshold"] >= dec["min_confidence"]


def _p(bundle, checkpoint, summary):
    name = bundle.model_for(checkpoint)
    return bundle.models[name].p_failure(bundle.spec(name).from_summary(summary))


MAKE_MODEL_ARGS = ["--seed", "0", "--augment-noise", "4"]  # the Makefile's `model` recipe


def test_make_model_trains_as_the_retrain_below():
    """The options this file retrains with are the Makefile's (a change to one shows here)."""
    recipe = next(line for line in (ROOT / "Makefile").read_text().splitlines()
                  if "default_model.npz" in line and "rcbht train" in line)
    assert recipe.split("default_model.npz", 1)[1].split() == MAKE_MODEL_ARGS


def test_default_bundle_is_trained_with_noise_copies():
    aug = load_bundle().meta["training"]["augment"]
    assert aug is not None and aug["copies"] == 4


@pytest.fixture(scope="module")
def retrained(data_dir, tmp_path_factory):
    """The default bundle trained again as `make model` does, in a fresh process."""
    out = tmp_path_factory.mktemp("retrain") / "again.npz"
    cmd = [sys.executable, "-m", "rcbht_monitor.cli", "train", str(data_dir), "-o", str(out),
           *MAKE_MODEL_ARGS, "--quiet"]
    subprocess.run(cmd, check=True, capture_output=True)
    return load_bundle(out)


def test_checkpoint_verdicts_regenerate(retrained, all_encoded):
    shipped, again = load_bundle(), retrained
    assert again.meta["training"]["data_sha256"] == shipped.meta["training"]["data_sha256"], (
        "the dev data differs from what the shipped bundle was trained on")
    worst = 0.0
    for e in all_encoded:
        for name, cp in e.checkpoints.items():
            summary = checkpoint_summary(cp.encoding, e.pattern)
            a, b = _p(shipped, name, summary), _p(again, name, summary)
            worst = max(worst, abs(a - b))
            assert (a >= 0.5) == (b >= 0.5), (e.trial.id, name, a, b)
    assert worst <= TOL, f"p_failure differs by {worst:.3g}: run `make model` and commit it"
    patterns = [e.pattern for e in all_encoded if len(e.pattern)]
    assert [shipped.failure_model.predict(x) for x in patterns] == \
        [again.failure_model.predict(x) for x in patterns]


def test_anytime_alarms_regenerate(retrained, all_encoded):
    shipped, again = load_bundle(), retrained
    a, b = shipped.anytime, again.anytime
    assert a.policy.k == b.policy.k and abs(a.policy.first - b.policy.first) <= TOL
    assert abs(a.policy.later - b.policy.later) <= TOL
    for tb in (e.prefixes for e in all_encoded):
        pa, pb = a.p_failure_rows(tb.X), b.p_failure_rows(tb.X)
        np.testing.assert_allclose(pa, pb, rtol=0, atol=TOL, err_msg=tb.trial_id)
        assert a.policy.first_alarm_table(tb, list(pa)) == \
            b.policy.first_alarm_table(tb, list(pb)), tb.trial_id


def test_decisions_regenerate(retrained, all_encoded):
    """The same thresholds, novelty references and outcomes (novelty within 1e-6: published
    rounded to 6 digits)."""
    shipped, again = load_bundle(), retrained
    assert set(shipped.decisions) == set(again.decisions)
    for name, d in shipped.decisions.items():
        e = again.decisions[name]
        assert abs(d.decision.fail_threshold - e.decision.fail_threshold) <= TOL, name
        assert abs(d.decision.novelty_threshold - e.decision.novelty_threshold) <= 1e-6, name
        np.testing.assert_allclose(d.raw, e.raw, rtol=0, atol=TOL, err_msg=name)
    for et in all_encoded:
        a, b = (x.predict_trial(et, anytime=False) for x in (shipped, again))
        assert [v["outcome"] for v in a] == [v["outcome"] for v in b], et.trial.id
        assert [v["novelty"] for v in a] == pytest.approx([v["novelty"] for v in b], abs=2e-6)
