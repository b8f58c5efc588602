"""One encoder pass per trial: its checkpoint encodings are the offline encodings of the
prefixes they close, its grid prefixes those of the anytime stream."""

from __future__ import annotations

import numpy as np
import pytest

from rcbht_monitor.features.checkpoints import EncodedTrial, trial_checkpoints
from rcbht_monitor.features.stream import EVAL_PERIOD, walk
from rcbht_monitor.io.serialize import encoding_dict
from rcbht_monitor.io.synthetic import synthetic_trial
from rcbht_monitor.io.trials import find_trials, load_trial
from rcbht_monitor.taxonomy import encode, load_config


def _per_prefix(trial, cfg):
    """The checkpoints as separate offline encodings of each prefix."""
    states = trial.reached_states()
    full = encode(trial.t, trial.wrench, states, config=cfg)
    out = []
    for j, (name, _) in enumerate(states):
        if j + 1 < len(states):
            n = int(np.searchsorted(trial.t, states[j + 1][1], side="left"))
            out.append((name, n, encode(trial.t[:n], trial.wrench[:n], states[:j + 1],
                                        config=cfg)))
        else:
            out.append((name, len(trial.t), full))
    return out + [("end", len(trial.t), full)]


def _trials(data_dir):
    out = [synthetic_trial(kind, seed) for kind in ("success", "failure") for seed in (0, 1)]
    for ds in ("SIM_HIRO_ONE_SA_SUCCESS", "SIM_HIRO_ONE_SA_ERROR_CHARAC",
               "REAL_HIRO_ONE_SA_SUCCESS", "REAL_HIRO_ONE_SA_ERROR_CHARAC"):
        found, _ = find_trials(data_dir / ds)
        out += [load_trial(p) for p in found[:: max(1, len(found) // 3)][:3]]
    return out


@pytest.mark.parametrize("profile", ["online", "reference"])
def test_checkpoints_equal_the_offline_encoding_of_their_prefix(data_dir, profile):
    cfg = load_config(profile)
    for trial in _trials(data_dir):
        got = trial_checkpoints(trial, cfg)
        want = _per_prefix(trial, cfg)
        assert [c.name for c in got] == [w[0] for w in want], trial.id
        for c, (name, n, enc) in zip(got, want):
            assert c.n_samples == n, (trial.id, name)
            assert encoding_dict(c.encoding) == encoding_dict(enc), (trial.id, name)
            assert c.encoding.states == enc.states and c.encoding.finished == enc.finished


def test_one_pass_gives_checkpoints_and_prefixes_in_sample_order(data_dir):
    trial = _trials(data_dir)[4]
    cfg = load_config("online")
    events = list(walk(trial, cfg, EVAL_PERIOD))
    counts = [n for _, _, n, _ in events]
    assert counts == sorted(counts)
    enc = EncodedTrial.of(trial, cfg, EVAL_PERIOD)
    prefixes = [(what, n) for kind, what, n, _ in events if kind == "prefix"]
    assert [n for _, n in prefixes] == enc.prefixes.n.tolist()
    assert list(enc.checkpoints) == [cp.name for kind, cp, _, _ in events if kind == "checkpoint"]
