"""The anytime alarm policies: k in a row, one alarm, chosen without training false alarms;
the shipped one only after first contact, with a threshold per state."""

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


def _table(label: int, p_state: list[int], contact: float | None) -> object:
    from rcbht_monitor.features.prefix import PrefixTable

    n = len(p_state)
    times = 0.1 * np.arange(1, n + 1)
    return PrefixTable("t", "SIM", label, times, np.arange(n), np.zeros((n, 1)),
                       np.array(p_state), 0.0, 0.1 * n + 0.05, contact)


def test_contact_policy_never_alarms_before_contact():
    pol = policy.ContactStatePolicy(first=0.7, later=0.99, k=1)
    tb = _table(1, [0, 0, 0, 0, 1, 1], contact=0.25)
    p = np.array([0.99, 0.99, 0.5, 0.8, 0.9, 0.995])
    assert pol.first_alarm_table(tb, p) == 3  # 0.1 and 0.2 s: before contact
    assert policy.ContactStatePolicy(0.95, 0.99).first_alarm_table(tb, p) == 5  # later bar
    assert pol.first_alarm_table(_table(1, [0] * 6, None), p) is None  # no contact: never
    assert policy.ContactStatePolicy(0.7, 0.99, k=2).first_alarm_table(tb, p) is None
    # a contact exactly at a grid time is detected by it
    assert pol.first_alarm_table(_table(1, [0] * 6, contact=0.4), p) == 3
    # chosen: no training success alarms; the first state's bar from its own evaluations
    succ = _table(0, [0, 0, 1, 1, 1, 1], contact=0.15)
    ps = np.array([0.99, 0.3, 0.97, 0.6, 0.5, 0.4])
    chosen, rows = policy.choose_contact_policy([succ, tb], [ps, p], ks=(1,))
    assert chosen.first_alarm_table(succ, ps) is None
    assert 0.5 <= chosen.first < 0.8 and 0.97 < chosen.later < 1.0
    assert chosen.first_alarm_table(tb, p) == 3
    assert [r["k"] for r in rows] == [1] and rows[0]["alarmed"] == 1.0


def test_contact_policy_online_state_steps_as_offline():
    pol = policy.ContactStatePolicy(0.7, 0.9, k=2)
    p = [0.95, 0.95, 0.8, 0.8, 0.8, 0.95, 0.95, 0.99]
    state = [0, 0, 0, 1, 1, 1, 1, 1]
    seen = [False, False, True, True, True, True, True, True]
    st = pol.start()
    fired = [st.step(v, s, c) for v, s, c in zip(p, state, seen)]
    # gated from index 2; index 2 passes the first state's 0.7, index 3 is Rotation's 0.9
    # bar: the run breaks; 5 and 6 pass it
    assert fired == [False] * 6 + [True, False]
    assert st.fired_at == pol.first_alarm(p, state, seen) == 6 and st.steps == len(p)


def test_contact_policy_round_trips_and_refuses_bad_fields():
    import pytest

    pol = policy.ContactStatePolicy(0.62, 0.999, 2)
    assert policy.ContactStatePolicy.from_dict(pol.to_dict()) == pol
    with pytest.raises(ValueError, match="kind 'contact-state'"):
        policy.ContactStatePolicy.from_dict({"threshold": 0.9, "k": 1})  # a /3 policy
    with pytest.raises(ValueError, match="policy.threshold_later"):
        policy.ContactStatePolicy.from_dict({**pol.to_dict(), "threshold_later": "x"})
    with pytest.raises(ValueError, match="policy.k"):
        policy.ContactStatePolicy.from_dict({**pol.to_dict(), "k": 0})


def _gate(threshold: float = 1.0):
    from rcbht_monitor.learn.uncertainty import PrefixNovelty

    ref = np.array([[0.0], [0.2], [0.4], [0.6]])
    return PrefixNovelty.of(ref, np.arange(4), k=2, threshold=threshold)


def test_a_novel_prefix_never_alarms_and_breaks_the_run():
    from dataclasses import replace

    import pytest

    gate = _gate()
    near, far = np.array([0.3]), np.array([50.0])
    assert gate.score(near) <= gate.threshold < gate.score(far)
    pol = policy.ContactStatePolicy(0.7, 0.9, k=2, novelty_gate=gate)
    p, state, seen = [0.95] * 6, [0] * 6, [True] * 6
    X = np.array([near, far, near, near, far, near])
    assert replace(pol, novelty_gate=None).first_alarm(p, state, seen) == 1
    assert pol.first_alarm(p, state, seen, X) == 3  # row 1 is novel: the run starts again
    assert pol.first_alarm(p, state, seen, np.array([far] * 6)) is None
    st = pol.start()
    assert [st.step(v, s, c, x) for v, s, c, x in zip(p, state, seen, X)] == \
        [False, False, False, True, False, False]
    # precomputed scores (a training trial's leave-one-out ones) decide alike
    scores = [gate.score(x) for x in X]
    assert pol.first_alarm(p, state, seen, novelty=scores) == 3
    with pytest.raises(ValueError, match="needs the prefix feature row"):
        pol.start().step(0.95, 0, True)


def test_the_gate_scores_only_evaluations_that_could_alarm():
    gate = _gate()
    far = np.array([50.0])
    st = policy.ContactStatePolicy(0.7, 0.9, novelty_gate=gate).start()
    assert not st.step(0.99, 0, False, far) and st.novelty is None  # before contact
    assert not st.step(0.5, 0, True, far) and st.novelty is None  # below the threshold
    assert not st.step(0.99, 0, True, far) and st.novelty == gate.score(far)
    assert st.step(0.99, 0, True, np.array([0.3])) and st.novelty == gate.score([0.3])
    assert not st.step(0.99, 0, True, far) and st.novelty is None  # fired: nothing scored
