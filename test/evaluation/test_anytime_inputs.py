"""``rcbht evaluate --protocol anytime`` on any input: labelled bags of a task with other state
names (one domain, the task's states and contact force), too few trials of a class, and the
HIRO folders (SIM / REAL apart, the figures of the former HIRO-only loader)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rcbht_monitor import cli
from rcbht_monitor.evaluation.anytime import anytime_protocol
from rcbht_monitor.evaluation.formatting import jsonable
from rcbht_monitor.features.prefix import first_contact
from rcbht_monitor.features.stream import grid_times
from rcbht_monitor.io.trials import iter_trials

from helpers.bags import CELL_STATES, TOPICS, cell_bag, task_file
from helpers.trials import pick

SIM_S, SIM_F = "SIM_HIRO_ONE_SA_SUCCESS", "SIM_HIRO_ONE_SA_ERROR_CHARAC"
REAL_S, REAL_F = "REAL_HIRO_ONE_SA_SUCCESS", "REAL_HIRO_ONE_SA_ERROR_CHARAC"
CONTACT = 1.5  # N: not HIRO's 2 N, so the report shows which one it used


def _labelled_bags(folder: Path, trials: list) -> tuple[Path, Path]:
    """``trials`` as one bag of a four-state task named otherwise (Reach, Turn, Push, Seat;
    its own topics, ``contact_force`` 1.5 N) and a LABELS.csv of their outcomes; returns the
    task file and the labels file."""
    task = task_file(folder, name="cell.yaml", states=CELL_STATES, end_states=["done"],
                     topics=TOPICS, contact_force=CONTACT)
    cell_bag(folder / "bags" / "cell", trials)
    labels = folder / "LABELS.csv"
    labels.write_text("trial,outcome\n" + "".join(
        f"bags/cell#{k},{t.outcome}\n" for k, t in enumerate(trials, 1)))
    return Path(task.path), labels


def _run(argv: list[str], capsys) -> dict:
    """Run ``rcbht evaluate --protocol anytime`` and return its anytime.json."""
    out = Path(argv[argv.index("--out") + 1])
    assert cli.main(["evaluate", "--protocol", "anytime", "--repeats", "1", "--quiet",
                     *argv]) == 0, capsys.readouterr().err
    assert (out / "anytime.md").is_file() and (out / "anytime_curve.png").stat().st_size
    return json.loads((out / "anytime.json").read_text())


def test_anytime_on_labelled_bags_of_another_task(data_dir, tmp_path, capsys):
    """Ten dev trials as a bag of another task, labelled: one domain named after the labels
    file, the task's states in the features, examples and report, its contact force."""
    trials = pick(data_dir, SIM_S, 4) + pick(data_dir, SIM_F, 6)
    task, labels = _labelled_bags(tmp_path, trials)
    out = tmp_path / "report"
    m = _run(["--task", str(task), "--labels", str(labels), "--out", str(out)], capsys)

    assert m["states"] == CELL_STATES
    assert m["contact_threshold_n"] == CONTACT
    assert list(m["domains"]) == ["LABELS"] and m["targets"] == []
    dom = m["domains"]["LABELS"]
    assert (dom["trials"], dom["successes"], dom["failures"], dom["folds"]) == (10, 4, 6, 4)
    names = {n for e in dom["examples"].values() for n, _ in e["states"]}
    assert names and names <= set(CELL_STATES)
    assert all(t.startswith("bags/cell#") for t in dom["examples"])
    # the contact of the task's contact_force, not of HIRO's 2 N
    contacts = [first_contact(t, CONTACT) for t in trials]
    want = np.median([c - t.t[0] for c, t in zip(contacts, trials) if c is not None])
    assert dom["median_contact_s"] == pytest.approx(want, abs=1e-3)
    assert dom["failures_scored_after_contact"] == sum(
        c is not None and bool((grid_times(t.t[0], t.t_end, 0.1) >= c).any())
        for c, t in zip(contacts, trials) if t.outcome == "failure") > 0
    run = dom["runs"][0]
    assert 0.0 <= run["false_alarm_rate"] <= 1.0 and 0.0 < run["alarmed_share"] <= 1.0
    assert dom["prefixes"] > 100 and dom["curve"]
    text = (out / "anytime.md").read_text()
    assert "states: `Reach`, `Turn`, `Push`, `Seat`" in text and "(LABELS)" in text
    assert "targets are stated for the HIRO domains" in text
    assert (out / "anytime_examples_LABELS.png").stat().st_size > 0


def test_anytime_says_how_many_trials_it_needs(data_dir, tmp_path, capsys):
    trials = pick(data_dir, SIM_S, 1) + pick(data_dir, SIM_F, 3)
    task, labels = _labelled_bags(tmp_path, trials)
    argv = ["evaluate", "--protocol", "anytime", "--task", str(task), "--labels", str(labels),
            "--quiet", "--out", str(tmp_path / "report")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "needs at least 2 success and 2 failure trials per domain" in err
    assert "domain LABELS has 1 success and 3 failure trials" in err
    assert not (tmp_path / "report" / "anytime.json").exists()


# main's figures (before the inputs were read as every protocol reads them) on HIRO_SUBSET,
# --repeats 1: those of the data and of the prefix model. The alarm policy's figures are
# compared with a run of the former loader below instead (the policy may change).
MAIN = {"REAL": {"trials": 4, "successes": 2, "failures": 2, "folds": 2, "prefixes": 642,
                 "failures_scored_after_contact": 2, "median_contact_s": 5.23,
                 "examples": {"REAL_HIRO_ONE_SA_ERROR_CHARAC/20160930-HIRO_ERROR-05": 0.903006,
                              "REAL_HIRO_ONE_SA_SUCCESS/20121127-HIROSA-S-20": 0.012771}},
        "SIM": {"trials": 7, "successes": 3, "failures": 4, "folds": 3, "prefixes": 459,
                "failures_scored_after_contact": 3, "median_contact_s": 3.34,
                "examples": {"SIM_HIRO_ONE_SA_ERROR_CHARAC/XX+x0.0192": 0.559922,
                             "SIM_HIRO_ONE_SA_SUCCESS/20120426-1732-SideApproach-S": 0.476542}}}
# short trials, to stay fast when the prefix cache is cold (REAL successes last 22 s or more)
REAL_PICKS = (f"{REAL_S}/20121127-HIROSA-S-19", f"{REAL_S}/20121127-HIROSA-S-20",
              f"{REAL_F}/20160930-HIRO_ERROR-05", f"{REAL_F}/20160930-HIRO_ERROR-06")


def _without_timing(m: dict) -> dict:
    m = {k: v for k, v in m.items() if k not in ("timing", "task", "states")}
    m["domains"] = {d: {k: v for k, v in r.items() if k not in ("seconds", "fit_seconds_mean")}
                    for d, r in m["domains"].items()}
    return m


def test_anytime_on_hiro_folders_keeps_its_figures(data_dir, tmp_path, capsys):
    paths = [str(t.path) for t in pick(data_dir, SIM_S, 3) + pick(data_dir, SIM_F, 4)]
    paths += [str(data_dir / name) for name in REAL_PICKS]
    m = _run([*paths, "--out", str(tmp_path / "report")], capsys)
    assert sorted(m["domains"]) == ["REAL", "SIM"] and m["targets"]
    assert m["contact_threshold_n"] == 2.0 and m["states"] == [
        "approach", "rotation", "insertion", "mating"]
    for dom, want in MAIN.items():
        got = m["domains"][dom]
        for key, v in want.items():
            if key == "examples":
                for trial, p_mean in v.items():
                    assert np.mean(got["examples"][trial]["p"]) == pytest.approx(p_mean,
                                                                                 abs=1e-4)
            else:
                assert got[key] == pytest.approx(v), (dom, key)
    # the former loader (HIRO folders only), the same protocol: every figure equal
    old = anytime_protocol(list(iter_trials(paths, report=lambda w: None)), repeats=1)
    assert json.loads(json.dumps(_without_timing(jsonable(old)))) == _without_timing(m)


def _table(dataset: str, label: int, contact: float | None, t_end: float = 4.0):
    from rcbht_monitor.features.prefix import PrefixTable

    times = np.arange(0.1, t_end + 1e-9, 0.1)
    return PrefixTable(f"{dataset}/t", dataset, label, times, np.arange(len(times)),
                       np.zeros((len(times), 1)), np.zeros(len(times), int), 0.0, t_end,
                       contact)


def test_domains_hiro_apart_anything_else_one():
    from rcbht_monitor.evaluation.anytime import check_contacts, split_domains

    hiro = [_table("SIM_HIRO_X", 0, None), _table("REAL_HIRO_X", 1, 1.0),
            _table("SIM_HIRO_Y", 1, 2.0)]
    assert {d: len(v) for d, v in split_domains(hiro).items()} == {"SIM": 2, "REAL": 1}
    mixed = [*hiro, _table("bags", 0, None)]  # one input that is no HIRO dataset: one domain
    assert {d: len(v) for d, v in split_domains(mixed, "cell").items()} == {"cell": 4}
    assert split_domains([]) == {}
    # failures the model can learn from: a grid evaluation at or after first contact
    check_contacts({"cell": [_table("b", 1, 1.0), _table("b", 1, 3.0)]}, 2.0)
    with pytest.raises(ValueError, match=r"at least 2 failure trials per domain with a "
                       r"contact; domain cell has 1 of 3; .*contact_force, 1.5 N"):
        check_contacts({"cell": [_table("b", 1, 1.0), _table("b", 1, None),
                                 _table("b", 1, 3.98, t_end=3.99), _table("b", 0, None)]}, 1.5)
