"""The anytime protocol: a small end-to-end CV, its report, and the contact ceiling."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rcbht_monitor.evaluation import anytime as at
from rcbht_monitor.evaluation import anytime_report
from rcbht_monitor.features import prefix as px
from rcbht_monitor.learn import prefix_model as pm
from rcbht_monitor.learn.policy import contact_seen as policy_contact_seen
from rcbht_monitor.taxonomy import load_config

from helpers.trials import pick

SIM_S = "SIM_HIRO_ONE_SA_SUCCESS"
SIM_F = "SIM_HIRO_ONE_SA_ERROR_CHARAC"


def test_small_cross_validation_end_to_end(data_dir, tmp_path):
    trials = pick(data_dir, SIM_S, 6) + pick(data_dir, SIM_F, 20)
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
    # restated recall: alarmed of the failures the contact oracle can catch
    assert run["alarmable"] == sim["failures_scored_after_contact"] > 0
    assert 0 <= run["alarmed_of_alarmable"] <= run["alarmable"]
    assert sim["summary"]["alarms_before_contact"]["max"] == 0  # never before contact
    assert run["alarmed"] <= run["alarmable"]
    # every contact-alarmable miss has one reason, in each variant's summary too
    for r in (run, sim["ungated_policy"]["runs"][0], sim["no_novelty_gate"]["runs"][0]):
        assert sum(r["alarmable_missed_by_reason"].values()) == \
            r["alarmable"] - r["alarmed_of_alarmable"]
    assert sim["no_novelty_gate"]["runs"][0]["alarmable_missed_by_reason"]["novelty gate"] == 0
    ungated = sim["ungated_policy"]["runs"][0]  # the comparison row, same models and folds
    assert ungated["failures"] == run["failures"] and 0.0 <= ungated["alarmed_share"] <= 1.0
    ceiling = sim["contact_ceiling"]["oracle_alarmed_share_by_grid"]
    assert ceiling["0.1"] == pytest.approx(sim["failures_scored_after_contact"] / 20)
    assert ceiling["0.1"] <= ceiling["0.05"] + 1e-9 and ceiling["0.05"] <= ceiling["0.02"] + 1e-9
    rates = [c["false_alarm_rate"] for c in sim["curve"]]
    assert rates == sorted(rates, reverse=True)  # a higher threshold never adds alarms
    assert {t["target"] for t in metrics["targets"]}
    path = anytime_report.write_anytime_report(metrics, tmp_path / "report")
    assert path.read_text().startswith("# Anytime failure detection")
    assert "| contact-alarmable failures missed, per repeat: blocked by the novelty gate" in \
        path.read_text()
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
    assert [r["contact"] is not None for r in rows] == \
        policy_contact_seen(table.times, table.contact).tolist()
    j = model.policy.first_alarm_table(table, model.p_table(table))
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


def test_miss_reason_names_the_gate_the_first_state_or_later_states():
    """A contact-alarmable failure that never alarmed: the novelty gate when the policy
    without it alarms; else whether any evaluation after contact was in the first state."""
    times = np.array([1.0, 1.1, 1.2, 1.3])

    def table(state):
        return px.PrefixTable("D/t", "D", 1, times, np.arange(4), np.zeros((4, 1)),
                              np.array(state), 0.0, 1.35, 1.1)

    assert at.miss_reason(table([0, 0, 1, 1]), alarmed_without_gate=True) == "novelty gate"
    assert at.miss_reason(table([0, 0, 1, 1]), alarmed_without_gate=False) == "first state"
    assert at.miss_reason(table([0, 1, 1, 1]), alarmed_without_gate=False) == \
        "later states only"  # the first state only before contact (t 1.0)
