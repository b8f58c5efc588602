"""Anytime failure detection: the grid rule, online == offline prefix features, the alarm
policy, and a small end-to-end CV."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rcbht_monitor.evaluation import anytime as at
from rcbht_monitor.features import prefix as px
from rcbht_monitor.features import stream
from rcbht_monitor.io.trials import Trial, find_trials, load_trial
from rcbht_monitor.learn import policy
from rcbht_monitor.learn import prefix_model as pm
from rcbht_monitor.taxonomy import encode, load_config

SIM_S = "SIM_HIRO_ONE_SA_SUCCESS"
SIM_F = "SIM_HIRO_ONE_SA_ERROR_CHARAC"


def _pick(data_dir, dataset, n):
    folders, _ = find_trials(data_dir / dataset)
    idx = np.linspace(0, len(folders) - 1, n).round().astype(int)
    return [load_trial(folders[i]) for i in sorted(set(idx))]


# ------------------------------------------------------------------------------ grid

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


# ---------------------------------------------------------------- online == offline

def test_prefix_features_equal_offline_encoding_of_the_prefix(data_dir):
    cfg = load_config("online")
    trial = load_trial(data_dir / SIM_S / "20160911-2207-SideApproach-S")
    table = px.prefix_table(trial, cfg, cache_dir=None)
    g, n = stream.grid_prefixes(trial.t)
    assert np.allclose(table.times, g) and (table.n == n).all()
    assert table.X.shape == (len(g), len(px.feature_names(cfg.axes)))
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
        assert px.STATES[table.state[j]] == px.current_state(enc)[0]


def test_features_do_not_see_the_warmup_and_are_bounded(data_dir):
    cfg = load_config("online")
    trial = load_trial(data_dir / SIM_F / "XX-y0.0100")
    table = px.prefix_table(trial, cfg, cache_dir=None)
    names = px.feature_names(cfg.axes)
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


# ------------------------------------------------------------------------ alarm policy

def test_policy_needs_k_consecutive_and_fires_once():
    pol = policy.AlarmPolicy(0.8, 3)
    assert pol.first_alarm([0.9, 0.9, 0.1, 0.9, 0.9, 0.1]) is None
    assert pol.first_alarm([0.1, 0.8, 0.85, 0.9, 0.95, 0.99]) == 3
    assert pol.first_alarm([0.9, 0.9]) is None
    assert policy.AlarmPolicy(0.8, 1).first_alarm([0.2, 0.81]) == 1
    seq = [0.9, 0.9, 0.9, 0.1, 0.9, 0.9, 0.9, 0.9]
    state = pol.start()
    fired = [state.step(p) for p in seq]
    assert fired == [False, False, True, False, False, False, False, False]
    assert state.fired and state.fired_at == pol.first_alarm(seq) == 2
    assert state.steps == len(seq)


def test_choose_policy_gives_no_training_false_alarm():
    rng = np.random.default_rng(0)
    succ = [np.clip(rng.normal(0.3, 0.1, 50), 0, 1) for _ in range(10)]
    succ[0][10] = 0.97  # one success spikes once: k=1 would need a threshold above it
    fail = [np.r_[np.full(10, 0.3), np.full(30, 0.95)] for _ in range(10)]
    times = [np.arange(40) * 0.1 for _ in fail]
    pol, rows = policy.choose_policy(succ, fail, times)
    assert pol.k > 1 and 0.5 <= pol.threshold < 0.95
    assert all(pol.first_alarm(p) is None for p in succ)
    assert all(pol.first_alarm(p) is not None for p in fail)
    assert {r["k"] for r in rows} == set(policy.K_CHOICES)


# ------------------------------------------------------------------------ end to end

def test_small_cross_validation_end_to_end(data_dir, tmp_path):
    trials = _pick(data_dir, SIM_S, 6) + _pick(data_dir, SIM_F, 20)
    metrics = at.anytime_protocol(trials, repeats=1, seed=0, folds=2, cache_dir=tmp_path,
                                  n_jobs=1)
    sim = metrics["domains"]["SIM"]
    assert sim["trials"] == 26 and sim["successes"] == 6 and sim["folds"] == 2
    for key in ("false_alarm_rate", "alarmed_share", "delay_start/median",
                "delay_contact/median", "fraction/median", "delay_start/p90"):
        assert key in sim["summary"]
    run = sim["runs"][0]
    assert 0.0 <= run["false_alarm_rate"] <= 1.0
    assert run["alarmed"] > 0 and 0.0 < run["alarmed_share"] <= 1.0
    hit = run["fraction"]["median_alarmed"]
    assert hit is not None and 0.0 < hit <= 1.0
    assert len(sim["examples"]) == 5 and sim["curve"]
    rates = [c["false_alarm_rate"] for c in sim["curve"]]
    assert rates == sorted(rates, reverse=True)  # a higher threshold never adds alarms
    assert {t["target"] for t in metrics["targets"]}
    path = at.write_anytime_report(metrics, tmp_path / "report")
    assert path.read_text().startswith("# Anytime failure detection")
    assert json.loads((tmp_path / "report" / "anytime.json").read_text())["protocol"] == \
        "anytime"
    assert (tmp_path / "report" / "anytime_curve.png").stat().st_size > 0
    assert (tmp_path / "report" / "anytime_examples_SIM.png").stat().st_size > 0

    # the online rule: streaming sample by sample gives the offline grid scores
    cfg = load_config("online")
    tables = [px.prefix_table(t, cfg, cache_dir=tmp_path) for t in trials]
    model = pm.PrefixModel(seed=0).fit(tables[1:])
    trial, table = trials[0], tables[0]
    mon = pm.AnytimeMonitor(model)
    for name, s in trial.states():
        mon.push_state(name, s)
    rows = []
    for t, w in zip(trial.t, trial.wrench):
        rows += mon.push(t, w)
    assert [r["n"] for r in rows] == table.n.tolist()
    np.testing.assert_allclose([r["p_failure"] for r in rows], model.p_table(table), rtol=0,
                               atol=1e-12)
    j = model.policy.first_alarm(model.p_table(table))
    assert [i for i, r in enumerate(rows) if r["alarm"]] == ([] if j is None else [j])


def test_contact_ceiling_is_the_oracle_at_contact():
    """The ceiling alarms at the first grid time at/after contact: a failure without contact,
    or one whose recording ends before the next grid time, is a miss (+inf in the median)."""
    import numpy as np

    from rcbht_monitor.evaluation.anytime import contact_ceiling
    from rcbht_monitor.features.prefix import PrefixTable

    def table(label, contact, t_end):
        times = np.arange(0.1, t_end + 1e-9, 0.1)
        return PrefixTable("t", "SIM_X", label, times, np.arange(len(times)),
                           np.zeros((len(times), 1)), np.zeros(len(times), int), 0.0, t_end,
                           contact)

    tables = [table(1, 3.05, 4.0),   # oracle at 3.1: fraction 0.775; contact after half
              table(1, 1.0, 4.0),    # oracle at 1.0: 0.25; recording goes on 3 s
              table(1, 3.95, 3.98),  # ends 0.03 s after contact, before any grid time
              table(1, None, 4.0),   # no contact at all
              table(1, 2.0, 4.0),    # oracle at 2.0: 0.5, contact not after half
              table(0, 1.0, 4.0)]    # a success does not count
    c = contact_ceiling(tables)
    assert c["oracle_alarmed_share"] == pytest.approx(3 / 5)
    assert c["oracle_fraction_median"] == pytest.approx(0.775)  # of .25 .5 .775 inf inf
    assert c["contact_after_half_share"] == pytest.approx(2 / 4)
    assert c["end_soon_after_contact_share"] == pytest.approx(1 / 4)


def test_prefix_table_cache_round_trips_without_pickle(data_dir, tmp_path):
    trial = _pick(data_dir, SIM_S, 1)[0]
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
