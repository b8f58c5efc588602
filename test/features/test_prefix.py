"""Anytime prefixes: the grid rule, online == offline prefix features, first contact, the cache."""

from __future__ import annotations

import numpy as np
import pytest

from rcbht_monitor.features import prefix as px
from rcbht_monitor.features import stream
from rcbht_monitor.io.trials import Trial, load_trial
from rcbht_monitor.taxonomy import encode, load_config

from helpers.trials import pick

SIM_S = "SIM_HIRO_ONE_SA_SUCCESS"
SIM_F = "SIM_HIRO_ONE_SA_ERROR_CHARAC"


def test_grid_is_every_period_from_the_first_sample():
    assert np.allclose(stream.grid_times(0.0, 1.0, 0.1), np.arange(1, 11) / 10)
    assert len(stream.grid_times(0.0, 0.995, 0.1)) == 9  # the end itself is not a grid point
    assert len(stream.grid_times(0.0, 0.05, 0.1)) == 0
    g = stream.grid_times(2.3, 3.0, 0.25)
    assert np.allclose(g, [2.55, 2.8])
    with pytest.raises(ValueError):
        stream.grid_times(0.0, 1.0, 0.0)


def test_grid_prefixes_hold_the_samples_up_to_the_grid_time():
    t = np.round(np.arange(0, 401) * 0.005 * 1e9) / 1e9  # 0 .. 2.0 s at 200 Hz
    g, n = stream.grid_prefixes(t, 0.1)
    assert len(g) == 20 and g[-1] == pytest.approx(2.0)
    assert n[0] == 21 and n[-1] == 401  # t <= 0.1 is 21 samples; the sample at g counts
    assert all(t[k - 1] <= gj < (t[k] if k < len(t) else np.inf) for gj, k in zip(g, n))
    g2, n2 = stream.grid_prefixes(t + 7.0, 0.1)  # grid from the first sample, not from 0
    assert np.allclose(g2 - 7.0, g) and (n2 == n).all()


def test_states_until_and_current_state():
    states = [("approach", 0.0), ("rotation", 1.0), ("insertion", 1.005)]
    assert px.states_until(states, 0.999) == [("approach", 0.0)]
    assert px.states_until(states, 1.005) == states


def test_prefix_features_equal_offline_encoding_of_the_prefix(data_dir):
    cfg = load_config("online")
    trial = load_trial(data_dir / SIM_S / "20160911-2207-SideApproach-S")
    table = px.prefix_table(trial, cfg, cache_dir=None)
    g, n = stream.grid_prefixes(trial.t)
    assert np.allclose(table.times, g) and (table.n == n).all()
    assert table.X.shape == (len(g), len(px.feature_names(cfg.axes, cfg.states)))
    states = trial.reached_states()
    # around the state changes, and a few others
    picks = {0, 5, len(g) - 1}
    for _, s in states[1:]:
        j = int(np.searchsorted(g, s))
        picks |= {max(j - 1, 0), min(j, len(g) - 1)}
    for j in sorted(picks):
        k = int(n[j])
        enc = encode(trial.t[:k], trial.wrench[:k], px.states_until(states, trial.t[k - 1]),
                     config=cfg)
        np.testing.assert_array_equal(px.prefix_features(enc), table.X[j], err_msg=f"grid {j}")
        assert cfg.states[table.state[j]] == px.current_state(enc)[0]


def test_features_do_not_see_the_warmup_and_are_bounded(data_dir):
    cfg = load_config("online")
    trial = load_trial(data_dir / SIM_F / "XX-y0.0100")
    table = px.prefix_table(trial, cfg, cache_dir=None)
    names = px.feature_names(cfg.axes, cfg.states)
    before = table.times - table.t0 <= px.WARMUP
    data_cols = [i for i, nm in enumerate(names) if not nm.startswith(("state:", "log1p"))]
    assert (table.X[before][:, data_cols] == 0).all()
    share = [i for i, nm in enumerate(names) if nm.startswith(("state:", "prefix:"))
             and ":range:" not in nm]
    assert (table.X[:, share] <= 1.0 + 1e-12).all()


def test_first_contact(data_dir):
    trial = load_trial(data_dir / SIM_S / "20160911-2207-SideApproach-S")
    c = px.first_contact(trial)
    assert c is not None and 3.0 < c < trial.reached_states()[1][1] + 0.2
    flat = Trial("flat", "X", None, np.arange(400) * 0.005, np.ones((400, 6)), [0.0])
    assert px.first_contact(flat) is None


def test_prefix_table_cache_round_trips_without_pickle(data_dir, tmp_path):
    trial = pick(data_dir, SIM_S, 1)[0]
    cfg = load_config("online")
    fresh = px.prefix_table(trial, cfg, cache_dir=tmp_path)
    (entry,) = tmp_path.glob("*.npz")
    with np.load(entry, allow_pickle=False) as z:  # plain arrays only
        assert set(z.files) == {"facts", "times", "n", "X", "state"}
    cached = px.prefix_table(trial, cfg, cache_dir=tmp_path)
    for k in ("times", "n", "X", "state"):
        assert np.array_equal(getattr(cached, k), getattr(fresh, k))
    for k in ("trial_id", "dataset", "label", "t0", "t_end", "contact", "state_starts"):
        assert getattr(cached, k) == getattr(fresh, k), k
    entry.write_bytes(b"broken")  # a broken entry is recomputed, not an error
    assert np.array_equal(px.prefix_table(trial, cfg, cache_dir=tmp_path).X, fresh.X)
