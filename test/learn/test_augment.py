"""Noise augmentation of the checkpoint classifiers' training set (learn/augment.py)."""

from __future__ import annotations

import numpy as np
import pytest

from rcbht_monitor import cli
from rcbht_monitor.io.synthetic import synthetic_trial
from rcbht_monitor.learn.augment import COPIES, NoiseAugment, augmented
from rcbht_monitor.learn.classifier import _folds
from rcbht_monitor.learn.training import train_bundle
from rcbht_monitor.taxonomy import load_config


def test_copies_change_only_the_wrench_at_rising_levels():
    trial = synthetic_trial("success", seed=1)
    aug = NoiseAugment(3, force_noise=0.03, moment_noise=0.003, seed=5)
    everything = aug.copies_of(trial, index=2, period=0.005)
    copies, sensors = everything[:3], everything[3:]
    assert [c.name for c in copies] == [f"{trial.name}~noise{k}" for k in (1, 2, 3)]
    assert [c.name for c in sensors] == [f"{trial.name}~{r}Hz{k}"
                                         for k, r in ((1, 500), (2, 1000), (3, 500))]
    for c in everything:
        assert c.outcome == trial.outcome and c.state_entries == trial.state_entries
        assert c.dataset == trial.dataset
    for c in sensors:  # a faster sensor averaged to the period: one sample per 5 ms again
        assert abs(len(c.t) - len(trial.t)) <= 1 + len(trial.state_entries)  # state breaks
        np.testing.assert_allclose(np.diff(c.t).mean(), 0.005, rtol=0.01)
    sds = []
    for c in copies:
        np.testing.assert_array_equal(c.t, trial.t)
        sds.append((c.wrench - trial.wrench).std(axis=0))
    sds = np.array(sds)
    assert (np.diff(sds, axis=0) > 0).all()  # copy k: k/K of the levels
    np.testing.assert_allclose(sds[-1], [0.03] * 3 + [0.003] * 3, rtol=0.1)
    again = aug.copies_of(trial, index=2, period=0.005)  # seeded by (seed, index, k)
    for a, b in zip(again, everything):
        np.testing.assert_array_equal(a.wrench, b.wrench)
    other = aug.copies_of(trial, index=3, period=0.005)
    assert not np.array_equal(other[0].wrench, copies[0].wrench)
    assert not np.array_equal(other[3].wrench, sensors[0].wrench)
    assert len(NoiseAugment(2, rates=()).copies_of(trial)) == 2
    assert NoiseAugment(0).copies_of(trial) == []
    with pytest.raises(ValueError):
        NoiseAugment(-1)


def test_inner_folds_keep_a_trial_and_its_copies_together():
    y = np.repeat([0, 1, 0, 1, 0, 1, 1, 0], 5)
    groups = np.repeat(np.arange(8), 5)
    folds = _folds(y, seed=0, groups=groups)
    for tr, te in folds.split(np.zeros(len(y)), y, groups):
        assert not set(groups[tr]) & set(groups[te])
        assert set(y[te]) == {0, 1}


@pytest.fixture(scope="module")
def few(small_set):
    by = {}
    for e in small_set:
        by.setdefault(e.trial.dataset, []).append(e)
    return [e for ds in sorted(by) for e in by[ds][:4]]


def test_training_adds_the_copies_to_the_checkpoint_classifiers(few):
    cfg = load_config("online")
    aug = NoiseAugment(1)  # one copy at the period, one of a 500 Hz sensor
    copies, groups = augmented(few, cfg, aug)
    assert len(copies) == 2 * len(few) and groups == [i for i in range(len(few)) for _ in "ab"]
    assert [c.trial.outcome for c in copies] == [few[g].trial.outcome for g in groups]
    assert [c.trial.id.rsplit("~", 1)[0] for c in copies] == [few[g].trial.id for g in groups]

    plain = train_bundle(few, cfg, search=False, anytime=False)
    bundle = train_bundle(few, cfg, search=False, anytime=False, augment=aug)
    assert plain.meta["training"]["augment"] is None
    assert bundle.meta["training"]["augment"] == aug.to_dict()
    assert bundle.meta["training"]["trials"] == len(few)
    for name, info in bundle.meta["checkpoints"].items():
        assert info["trained_on"] == plain.meta["checkpoints"][name]["trained_on"]
        if not info["fallback"] and info.get("decision") != "success-only":
            # its own classifier: its trials' copies that reach the checkpoint
            reach = [c for c in copies if name in c.checkpoints]
            assert info["augmented_rows"] == len(reach) > 0
    # same shape of model, other fitted numbers (the copies are training rows)
    a, b = plain.models["end"], bundle.models["end"]
    assert a.n_features == b.n_features
    assert [v["checkpoint"] for v in bundle.predict_trial(few[0], anytime=False)] == \
        list(few[0].checkpoints)


def test_cli_default_off_and_on():
    """Off by default (the shipped bundle is trained without copies); K on request."""
    parser = cli.build_parser()
    assert parser.parse_args(["train", "d", "-o", "m.npz"]).augment_noise == 0
    assert parser.parse_args(["train", "d", "-o", "m.npz", "--augment-noise", str(COPIES)]
                             ).augment_noise == COPIES


def test_a_trials_copies_weigh_as_much_as_the_trial(few, monkeypatch):
    from rcbht_monitor.learn import training

    seen = {}
    fit = training.CheckpointClassifier.fit

    def spy(self, X, y, groups=None, sample_weight=None):
        seen[len(seen)] = (np.asarray(groups), np.asarray(sample_weight))
        return fit(self, X, y, groups, sample_weight)

    monkeypatch.setattr(training.CheckpointClassifier, "fit", spy)
    cfg = load_config("online")
    copies = augmented(few, cfg, NoiseAugment(2))
    training.train_checkpoints(few, cfg, search=False, copies=copies, copy_weight=1.0)
    assert seen
    for groups, w in seen.values():
        total = np.bincount(groups, weights=w)
        present = np.unique(groups)
        np.testing.assert_allclose(total[present], 2.0)  # the trial 1, its 4 copies 1
