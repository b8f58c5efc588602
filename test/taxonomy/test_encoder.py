"""Online equals offline: streaming snapshots equal the offline encoding of the same prefix."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.offline import check_online_offline, encodings_equal, stream_checkpoints
from rcbht_monitor.io.trials import find_trials, load_trial
from rcbht_monitor.taxonomy import Encoder, encode, load_config

from conftest import NOISY_TASK

DATASETS = ("SIM_HIRO_ONE_SA_SUCCESS", "SIM_HIRO_ONE_SA_ERROR_CHARAC",
            "REAL_HIRO_ONE_SA_SUCCESS", "REAL_HIRO_ONE_SA_ERROR_CHARAC")
PER_DATASET = 6


def _sample(data_dir, dataset):
    folders, _ = find_trials(data_dir / dataset)
    idx = np.linspace(0, len(folders) - 1, PER_DATASET).round().astype(int)
    return [folders[i] for i in sorted(set(idx))]


@pytest.mark.parametrize("dataset", DATASETS)
@pytest.mark.parametrize("profile", ["online", "reference", "noisy"])
def test_snapshots_equal_offline_prefixes(data_dir, dataset, profile):
    cfg = load_config(None, NOISY_TASK) if profile == "noisy" else load_config(profile)
    for folder in _sample(data_dir, dataset):
        trial = load_trial(folder)
        assert check_online_offline(trial, cfg), f"{trial.id} ({profile})"


def test_checkpoints_are_state_starts_and_end(data_dir):
    trial = load_trial(data_dir / "SIM_HIRO_ONE_SA_SUCCESS" / "20160911-2207-SideApproach-S")
    cps = stream_checkpoints(trial)
    assert [j for _, j, _ in cps] == [1, 2, 3, 4]
    assert cps[-1][0] == len(trial.t)
    assert cps[-1][2].finished


def test_blocks_of_any_size_equal_sample_by_sample(data_dir):
    trial = load_trial(data_dir / "REAL_HIRO_ONE_SA_ERROR_CHARAC" / "20160930-HIRO_ERROR-06")
    one = Encoder()
    for t, row in zip(trial.t, trial.wrench):
        one.push(t, row)
    blocks = Encoder()
    rng = np.random.default_rng(3)
    cuts = np.sort(rng.choice(len(trial.t), 40, replace=False))
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(trial.t)]):
        blocks.push_block(trial.t[a:b], trial.wrench[a:b])
    assert encodings_equal(one.snapshot(), blocks.snapshot())
    assert encodings_equal(one.finish(), encode(trial.t, trial.wrench))
