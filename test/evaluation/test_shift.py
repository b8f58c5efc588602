"""Shift protocols: sessions from real trial names, the deviation magnitude, and the
boundary and calibration tables."""

from __future__ import annotations

import numpy as np
import pytest

from rcbht_monitor.evaluation import shift as sh
from rcbht_monitor.evaluation.operator import Decision, TrialRecord
from rcbht_monitor.io.trials import find_trials, named_failure_class


def _dev(data_dir):
    names, doms, labels = [], [], []
    for ds in sorted(p.name for p in data_dir.iterdir() if p.is_dir()):
        found, _ = find_trials(data_dir / ds)
        for f in found:
            names.append(f.name)
            doms.append(ds.split("_", 1)[0])
            labels.append(int("_ERROR" in ds))
    return names, doms, np.array(labels)


def test_sessions_from_the_names():
    names = ["20160729-2221-SideApproach-S", "20160729-2351-SideApproach-S",
             "20160730-0008-SideApproach-S", "20160911-2039-SideApproach-S",
             "20121127-HIROSA-S-01", "20121127-HIROSA-S-03", "XX+x0.0006+r0.4552"]
    doms = ["SIM"] * 4 + ["REAL"] * 2 + ["SIM"]
    s = sh.sessions(names, doms)
    assert s[:4] == ["SIM:20160729-2221"] * 3 + ["SIM:20160911-2039"]  # past midnight: one
    assert s[4:6] == ["REAL:20121127"] * 2
    assert s[6] is None
    assert sh.recorded_at("XX-y0.0002") is None


def test_session_folds_of_the_dev_data_hold_both_classes(data_dir):
    names, doms, y = _dev(data_dir)
    sim = [i for i, d in enumerate(doms) if d == "SIM"]
    sess = sh.sessions([names[i] for i in sim], ["SIM"] * len(sim))
    assert len({s for s in sess if s}) == 3  # 2012, July 2016, September 2016
    strata = [named_failure_class(names[i]) or "success" for i in sim]
    for seed in (0, 1):
        splits, kept, dropped = sh.session_splits(sess, y[sim], strata, seed)
        assert len(splits) == 3 and not dropped
        tested = np.concatenate([te for _, te in splits])
        assert sorted(tested) == list(range(len(sim)))  # every trial left out once
        for (tr, te), name in zip(splits, kept):
            assert set(y[sim][te]) == {0, 1} and set(y[sim][tr]) == {0, 1}
            left = {sess[i] for i in te if sess[i]}
            assert left == {name}  # one session's successes, plus undated failures
            assert not {sess[i] for i in tr} & left
    real = [i for i, d in enumerate(doms) if d == "REAL"]
    sess = sh.sessions([names[i] for i in real], ["REAL"] * len(real))
    splits, kept, dropped = sh.session_splits(sess, y[real], ["x"] * len(real), 0)
    assert not splits and len(dropped) == 2  # one session per class: nothing to train on


def test_deviation_magnitude_of_dev_names(data_dir):
    names, doms, y = _dev(data_dir)
    assert sh.deviation_magnitude("XX+x0.0006+r0.4552") == pytest.approx(0.4552 / 0.5)
    assert sh.deviation_magnitude("XX-y0.0002") == pytest.approx(0.02)
    assert sh.deviation_magnitude("XX") is None
    assert sh.deviation_magnitude("20160911-2039-SideApproach-S") is None
    fails = [n for n, d, v in zip(names, doms, y) if d == "SIM" and v == 1]
    bins = [sh.magnitude_bin(sh.deviation_magnitude(n)) for n in fails]
    assert bins.count("no offset") == 1  # the lone "XX"
    assert sh.magnitude_bin(0.1) == "0-0.25" and sh.magnitude_bin(1.7) == ">= 1"
    assert all(b in {"0-0.25", "0.25-0.5", "0.5-0.75", "0.75-1", ">= 1", "no offset"}
               for b in bins)
    assert len(set(bins)) == 6


def _rec(name: str, label: int, p: float, t: float = 4.0) -> TrialRecord:
    verdict = "failure" if p >= 0.5 else "success"
    return TrialRecord(name, "SIM", label, 5.0, 3.9,
                       [Decision("approach", t, verdict, p), Decision("end", 5.0, verdict, p)])


def test_boundary_bins_and_calibration():
    recs = [_rec("SIM_X/XX-y0.0010", 1, 0.4), _rec("SIM_X/XX-y0.0020", 1, 0.95),
            _rec("SIM_X/XX+r0.45", 1, 0.99), _rec("SIM_S/20160911-2039-S", 0, 0.05)]
    b = sh.boundary_bins(recs)
    assert list(b) == ["0-0.25", "0.75-1"]
    assert b["0-0.25"]["trials"] == 2 and b["0-0.25"]["alarmed_share"] == pytest.approx(0.5)
    assert b["0-0.25"]["confident_failure_share"] == pytest.approx(0.5)
    assert b["0-0.25"]["uncertain_share"] == 0.0
    assert b["0.75-1"]["alarmed_share"] == 1.0
    cal = sh.calibration(recs, bins=10)
    rows = {r["lo"]: r for r in cal["approach"]}
    assert rows[0.0]["n"] == 1 and rows[0.0]["failure_share"] == 0.0
    assert rows[0.9]["n"] == 2 and rows[0.9]["failure_share"] == 1.0
    assert rows[0.9]["mean_p"] == pytest.approx(0.97)
