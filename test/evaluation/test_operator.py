"""The operator-level figures: the latched alarm on hand-built decisions, its agreement with
the monitor's rule on real verdicts, and a small out-of-fold run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rcbht_monitor.evaluation import operator as op
from rcbht_monitor.evaluation.operator import Decision, TrialRecord


def _rec(label: int, decisions: list[Decision], duration: float = 10.0,
         contact: float | None = 4.0, name: str = "t") -> TrialRecord:
    return TrialRecord(name, "SIM", label, duration, contact, decisions)


def test_latch_takes_the_first_confident_failure_or_alarm():
    ds = [Decision("approach", 3.0, "success", 0.2), Decision("rotation", 6.0, "failure", 0.8),
          Decision("alarm", 4.5, "failure", 0.999), Decision("end", 10.0, "failure", 0.9)]
    first = op.latch(ds)
    assert first is not None and first.checkpoint == "alarm" and first.t == 4.5
    assert op.latch(ds[:2] + ds[3:]).checkpoint == "rotation"
    assert op.latch(ds[:1]) is None
    # an uncertain failure verdict never latches; a confident one later does
    unsure = [Decision("approach", 3.0, "failure", 0.7, outcome="uncertain"),
              Decision("end", 10.0, "uncertain", 0.6), Decision("mating", 9.0, "failure", 0.9)]
    assert op.latch(unsure).checkpoint == "mating"
    assert op.latch(unsure[:2]) is None
    # a threshold re-decides checkpoint verdicts, never the anytime alarm
    assert op.latch(ds[:2] + ds[3:], threshold=0.85).checkpoint == "end"
    assert op.latch([ds[0], ds[2]], threshold=0.9999).checkpoint == "alarm"


def test_summary_counts_trials_not_verdicts():
    recs = [
        _rec(0, [Decision("approach", 3.0, "success", 0.1), Decision("end", 10.0, "success",
                                                                       0.1)]),
        _rec(0, [Decision("approach", 3.0, "failure", 0.6),  # one false alarm, two verdicts
                 Decision("end", 10.0, "failure", 0.7)]),
        _rec(0, [Decision("end", 10.0, "success", 0.3, outcome="uncertain")]),
        _rec(0, [Decision("end", 10.0, "success", 0.2)]),
        _rec(1, [Decision("approach", 4.0, "success", 0.4), Decision("alarm", 4.1, "failure",
                                                                       0.99)], duration=5.0),
        _rec(1, [Decision("approach", 5.0, "failure", 0.9)], duration=5.0, contact=4.5),
        _rec(1, [Decision("approach", 5.0, "success", 0.2)], duration=5.0, contact=None),
    ]
    s = op.summarise_records(recs)
    assert s["successes"] == 4 and s["false_alarms"] == 1
    assert s["false_alarm_rate"] == pytest.approx(0.25)
    assert s["alarmed"] == 2 and s["alarmed_share"] == pytest.approx(2 / 3)
    assert s["alarmed_by_anytime_first"] == 1
    assert s["by_fraction"]["0.25"] == 0.0
    assert s["by_fraction"]["1.0"] == pytest.approx(2 / 3)
    assert s["fraction_median"] == pytest.approx(1.0)  # 0.82, 1.0 and a miss (never)
    assert s["failures_with_contact"] == 2 and s["alarms_before_contact"] == 0
    assert s["by_contact_delay"]["0.1"] == pytest.approx(0.5)  # 0.1 s and 0.5 s after contact
    assert s["delay_contact_median"] == pytest.approx(0.3)
    assert s["uncertain_share"] == pytest.approx(1 / 9)  # 9 checkpoint verdicts
    out = recs[5].outcome()
    assert out["by"] == "approach" and out["delay_contact"] == pytest.approx(0.5)
    assert recs[6].outcome()["fraction"] == math.inf


def test_aggregate_worst_repeat_and_undefined_median():
    runs = [{"false_alarm_rate": 0.0, "alarmed_share": 1.0, "fraction_median": 0.5},
            {"false_alarm_rate": 0.1, "alarmed_share": 0.9, "fraction_median": None}]
    agg = op.aggregate(runs)
    assert agg["false_alarm_rate"]["mean"] == pytest.approx(0.05)
    assert agg["false_alarm_rate"]["worst"] == pytest.approx(0.1)
    assert agg["alarmed_share"]["worst"] == pytest.approx(0.9)
    assert agg["fraction_median"]["worst"] is None  # a repeat where half never alarmed
    assert agg["fraction_median"]["undefined"] == 1


def test_record_round_trip():
    r = _rec(1, [Decision("alarm", 1.0, "failure", 0.99), Decision("end", 2.0, "success", 0.1,
                                                                     "success")])
    assert TrialRecord.from_dict(r.to_dict()) == r


def test_bundle_scores_latch_as_the_operator_records(bundle, small_set):
    """``rcbht evaluate --model``: the operator summary built from ``rcbht predict``'s
    records latches the same trials as the per-class latched-alarm counts."""
    from rcbht_monitor.evaluation.bundle_scores import score_bundle

    picked = small_set[::3]
    scores = score_bundle(bundle, picked)
    op_s, trials = scores["operator"], scores["trials"]
    assert op_s["successes"] == trials["success"]["n"]
    assert op_s["false_alarms"] == trials["success"]["alarmed"]
    assert op_s["alarmed"] == trials["failure"]["alarmed"] > 0
    assert op_s["by_fraction"]["1.0"] == pytest.approx(trials["failure"]["rate"], abs=1e-6)
    assert 0.0 < op_s["fraction_median"] <= 1.0


@pytest.fixture(scope="module")
def sim_tables(small_set, tmp_path_factory):
    """The small set's SIM trials and their prefix tables."""
    from rcbht_monitor.features.prefix import prefix_tables

    sim = [e for e in small_set if e.trial.dataset.startswith("SIM")]
    cache = tmp_path_factory.mktemp("prefixes")
    return sim, {tb.trial_id: tb for tb in prefix_tables([e.trial for e in sim], "online",
                                                         cache_dir=cache, n_jobs=1)}


def test_out_of_fold_records_on_dev_trials(sim_tables):
    """Every trial gets one record per repeat from models that never saw it."""
    from rcbht_monitor.taxonomy import load_config

    cfg = load_config("online")
    sim, tables = sim_tables
    res = op.operator_cv(sim, tables, cfg, repeats=1, folds=2, search=False)["domains"]["SIM"]
    recs = [TrialRecord.from_dict(r) for r in res["records"][0]]
    assert sorted(r.trial for r in recs) == sorted(e.trial.id for e in sim)
    assert {r.fold for r in recs} == {0, 1}
    for r in recs:
        names = [d.checkpoint for d in r.decisions]
        cps = [n for n in names if n not in op.ALARMS]
        assert cps[-1] == "end" and len(cps) == len(set(cps))  # each checkpoint once, end last
        assert len(names) - len(cps) == len(set(names) - set(cps))  # at most one alarm a kind
        assert all(0.0 <= d.t <= r.duration + 1e-9 for d in r.decisions)
    run = res["runs"][0]
    assert run["successes"] + run["failures"] == len(sim)
    assert 0.0 <= run["false_alarm_rate"] <= 1.0 and run["alarmed_share"] > 0.5
    rates = [row["false_alarm_rate"]["mean"] for row in res["sweep"]]
    assert rates == sorted(rates, reverse=True)  # a higher threshold never adds alarms
    ungated = res["variants"]["ungated anytime policy (shipped up to rcbht.model/3)"]
    only = res["variants"]["checkpoint verdicts only"]["alarmed_share"]["mean"]
    assert only <= run["alarmed_share"] + 1e-12  # an anytime alarm only adds alarms
    # the shipped anytime policy waits for contact: no alarm before it that the checkpoint
    # verdicts alone would not raise
    only_pre = res["variants"]["checkpoint verdicts only"]["alarms_before_contact"]["values"]
    assert run["alarms_before_contact"] == only_pre[0]
    assert ungated["alarmed_share"]["values"][0] is not None


def test_thesis_split_scores_only_the_test_half(sim_tables, tmp_path):
    from rcbht_monitor.evaluation.protocols import thesis_split
    from rcbht_monitor.features.labels import label_of
    from rcbht_monitor.taxonomy import load_config

    sim, tables = sim_tables
    full = op.operator_thesis(sim, tables, load_config("online"), search=False)
    res = full["domains"]
    recs = res["SIM"]["records"][0]
    _, test = thesis_split(np.array([label_of(e.trial) for e in sim]), 0)
    assert sorted(r["trial"] for r in recs) == sorted(sim[i].trial.id for i in test)
    assert res["SIM"]["runs"][0]["successes"] + res["SIM"]["runs"][0]["failures"] == len(test)
    # the report: its own key, beside the thesis protocol's metrics["thesis"]
    from rcbht_monitor.evaluation.operator_report import operator_lines

    lines = operator_lines({"thesis": {"tasks": {}}, "thesis_operator": full}, tmp_path)
    row = next(x for x in lines if x.startswith("| thesis 50/50 split | SIM |"))
    assert f"| {len(test) - res['SIM']['runs'][0]['failures']} |" in row


def test_stratified_splits_cover_every_trial_once():
    y = np.array([0] * 4 + [1] * 10)
    splits = op.stratified_splits(y, 5, 0)
    assert len(splits) == 4  # capped by the 4 successes
    test = np.concatenate([te for _, te in splits])
    assert sorted(test) == list(range(14))
    assert all(set(y[te]) == {0, 1} for _, te in splits)
