"""Trial I/O: parsing, anomalies reported as warnings naming the trial, clear format errors."""

from __future__ import annotations

import numpy as np
import pytest

from rcbht_monitor.io.trials import (
    Deviation,
    TrialFormatError,
    find_trials,
    iter_trials,
    load_trial,
    outcome_from_name,
    parse_deviation,
)


def _write_trial(root, name="T1", torques=None, states="0\n1.0\n", state_file="R_State.dat"):
    folder = root / "SYN_SUCCESS" / name
    folder.mkdir(parents=True)
    if torques is None:
        t = np.arange(400) * 0.005
        torques = "".join(f"{v:g}\t" + "\t".join(f"{np.sin(v + k):.5f}" for k in range(6)) + "\n"
                          for v in t)
    (folder / "R_Torques.dat").write_text(torques)
    if states is not None:
        (folder / state_file).write_text(states)
    return folder


def _codes(trial):
    return {w.code for w in trial.warnings}


def test_outcome_and_deviation_from_names():
    assert outcome_from_name("SIM_HIRO_ONE_SA_SUCCESS") == "success"
    assert outcome_from_name("REAL_HIRO_ONE_SA_ERROR_CHARAC") == "failure"
    assert outcome_from_name("my_FAILURES") == "failure"
    assert outcome_from_name("mystery") is None
    dev = parse_deviation("XX+x0.0075-y0.0085+r0.08725")
    assert dev == Deviation(x=0.0075, y=-0.0085, r=0.08725)
    assert dev.pattern == "+x-y+r"
    assert parse_deviation("XX-y0.0095").pattern == "-y"
    assert parse_deviation("XX+r0.2618") == Deviation(r=0.2618)
    assert parse_deviation("XX").pattern == ""
    assert parse_deviation("20160930-HIRO_ERROR-05") is None


def test_load_synthetic_trial(tmp_path):
    trial = load_trial(_write_trial(tmp_path, states="0\n0.5\n1.0\n1.5\n"))
    assert trial.id == "SYN_SUCCESS/T1"
    assert trial.outcome == "success"
    assert trial.wrench.shape == (400, 6)
    assert trial.state_vector() == [0.0, 0.5, 1.0, 1.5, trial.t_end]
    assert [n for n, *_ in trial.intervals()] == ["approach", "rotation", "insertion", "mating"]
    assert load_trial(trial.path, outcome="failure").outcome == "failure"


@pytest.mark.parametrize("content, where", [
    ("0 1 2 3 4 5 6\n0.005 1 2 x 4 5 6\n", ":2: non-numeric"),
    ("0 1 2 3 4 5 6\n0.005 1 2 3 4 5\n", ":2: expected 7 columns"),
    ("0 1 2 3 4 5 6\n0.005 1 2 3 4 5 6\n0.005 1 2 3 4 5 6\n", ":3: time 0.005 does not increase"),
    ("0 1 2 3 4 5 nan\n", ":1: non-finite"),
    ("", "no samples"),
])
def test_malformed_torques_name_file_and_line(tmp_path, content, where):
    folder = _write_trial(tmp_path, torques=content)
    with pytest.raises(TrialFormatError, match=f"R_Torques.dat{where}" if where[0] == ":"
                       else where):
        load_trial(folder)


def test_malformed_state_file(tmp_path):
    with pytest.raises(TrialFormatError, match=r"R_State.dat:2: not a time"):
        load_trial(_write_trial(tmp_path, states="0\nabc\n"))


def test_crlf_and_missing_torques(tmp_path):
    t = np.arange(50) * 0.005
    crlf = "".join(f"{v:g} 1 2 3 4 5 6\r\n" for v in t)
    trial = load_trial(_write_trial(tmp_path, torques=crlf, states="0\r\n0.1\r\n"))
    assert len(trial.t) == 50 and trial.state_entries == [0.0, 0.1]
    assert {"torques-format", "state-format"} <= _codes(trial)
    empty = tmp_path / "SYN_SUCCESS" / "T2"
    empty.mkdir()
    (empty / "R_Torques.dat~HEAD").write_text("")
    with pytest.raises(FileNotFoundError, match=r"SYN_SUCCESS/T2: no R_Torques.dat .*~HEAD"):
        load_trial(empty)
    folders, skipped = find_trials(tmp_path / "SYN_SUCCESS")
    assert [f.name for f in folders] == ["T1"]
    assert [w.code for w in skipped] == ["no-torques"] and "T2" in skipped[0].trial


def test_state_anomalies_are_warnings(tmp_path):
    beyond = load_trial(_write_trial(tmp_path, "beyond", states="0\n52.61\n"))
    assert "state-after-data" in _codes(beyond)
    assert beyond.state_vector() == [0.0, 52.61, beyond.t_end]  # the original's vector
    assert [n for n, *_ in beyond.intervals()] == ["approach"]
    assert beyond.reached_states() == [("approach", 0.0)]
    back = load_trial(_write_trial(tmp_path, "back", states="0\n1.0\n0.5\n"))
    assert "state-not-monotonic" in _codes(back)
    empty = load_trial(_write_trial(tmp_path, "empty", states=""))
    assert "empty-state-file" in _codes(empty)
    assert empty.states() == [("approach", 0.0)]
    none = load_trial(_write_trial(tmp_path, "none", states=None))
    assert "no-state-file" in _codes(none)
    alt = load_trial(_write_trial(tmp_path, "alt", state_file="State.dat"))
    assert "state-dat" in _codes(alt) and alt.state_entries == [0.0, 1.0]


def test_unknown_outcome_warns(tmp_path):
    folder = tmp_path / "mystery" / "T"
    folder.mkdir(parents=True)
    (folder / "R_Torques.dat").write_text("0 1 2 3 4 5 6\n0.005 1 2 3 4 5 6\n")
    trial = load_trial(folder)
    assert trial.outcome is None and "unknown-outcome" in _codes(trial)


def test_dev_data_anomalies(data_dir):
    sim_f = data_dir / "SIM_HIRO_ONE_SA_ERROR_CHARAC"
    assert "state-after-data" in _codes(load_trial(sim_f / "XX"))
    assert "state-dat" in _codes(load_trial(sim_f / "XX+y0.0080"))
    assert "state-at-data-end" in _codes(load_trial(sim_f / "XX+r0.0167"))
    real_f = data_dir / "REAL_HIRO_ONE_SA_ERROR_CHARAC"
    assert "empty-state-file" in _codes(load_trial(real_f / "20160930-HIRO_ERROR-05"))
    real_s = load_trial(data_dir / "REAL_HIRO_ONE_SA_SUCCESS" / "20121127-HIROSA-S-24")
    assert "short-state" in _codes(real_s)
    crlf = load_trial(data_dir / "SIM_HIRO_ONE_SA_SUCCESS" / "20120426-1732-SideApproach-S")
    assert "state-format" in _codes(crlf)


def test_whole_dev_data_loads(data_dir):
    seen = []
    trials = list(iter_trials([data_dir], report=seen.append))
    assert len(trials) == 374
    assert {t.outcome for t in trials} == {"success", "failure"}
    assert all(w.trial for w in seen)
