"""The anytime alarm policy: k in a row, one alarm, chosen without training false alarms."""

from __future__ import annotations

import numpy as np

from rcbht_monitor.learn import policy

SIM_S = "SIM_HIRO_ONE_SA_SUCCESS"


SIM_F = "SIM_HIRO_ONE_SA_ERROR_CHARAC"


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
