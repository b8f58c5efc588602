"""The ``rcbht`` command line: defaults and help, options, error messages, evaluate --model."""

from __future__ import annotations

from pathlib import Path

import pytest

from rcbht_monitor import cli


def _help(capsys, *argv: str) -> str:
    """The help text of ``rcbht ARGV --help``, whitespace collapsed."""
    with pytest.raises(SystemExit) as exc:
        cli.main([*argv, "--help"])
    assert exc.value.code == 0
    return " ".join(capsys.readouterr().out.split())


@pytest.mark.parametrize("command", ["encode", "plot", "train", "evaluate"])
def test_profile_default_is_online_and_help_says_so(capsys, command):
    assert "default: the task's default_profile, online for hiro_snap" in _help(capsys, command)


def test_encode_and_plot_default_to_online():
    parser = cli.build_parser()
    for argv in (["encode", "T", "--out", "O"], ["plot", "T", "-o", "x.png"]):
        assert cli._config(parser.parse_args(argv)).profile.name == "online"


def test_version(capsys):
    from rcbht_monitor import __version__

    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"rcbht {__version__}"


@pytest.mark.parametrize("argv, verbose", [
    (["predict", "T"], False), (["-v", "predict", "T"], True), (["predict", "-v", "T"], True),
    (["predict", "T", "--verbose"], True), (["-v", "encode", "T", "-v", "--out", "O"], True),
    (["replay", "-v", "T"], True), (["evaluate", "D", "-v", "--out", "O"], True),
])
def test_verbose_before_or_after_the_command(argv, verbose):
    assert cli.build_parser().parse_args(argv).verbose is verbose


def _trials_off_zero(root: Path, n: int) -> Path:
    """``n`` synthetic trials whose first state starts at 0.5 s (one warning each)."""
    from rcbht_monitor.io.synthetic import synthetic_trial, write_trial

    dataset = root / "SYN_SUCCESS"
    for k in range(n):
        trial = synthetic_trial("success", seed=k, duration=2.0)
        trial.state_entries = [0.5, *trial.state_entries[1:]]
        write_trial(trial, dataset / f"T{k}")
    return dataset


def test_warning_summary_hint_is_true(tmp_path, capsys):
    """The summary says -v lists every warning; -v after the command does."""
    dataset = _trials_off_zero(tmp_path, 4)
    assert cli.main(["predict", str(dataset)]) == 0
    err = capsys.readouterr().err
    assert "warning: 4 trials [approach-not-at-zero]" in err and "add -v to list them all" in err
    assert cli.main(["predict", str(dataset), "-v"]) == 0
    err = capsys.readouterr().err
    assert all(f"SYN_SUCCESS/T{k}: the first state starts at 0.5 s" in err for k in range(4))


@pytest.mark.parametrize("command", [["predict"], ["train", "-o", "M.npz"],
                                     ["encode", "--out", "O"], ["plot", "-o", "x.png"],
                                     ["replay"], ["convert", "-o", "B"]])
def test_a_file_given_for_a_trial_folder(tmp_path, capsys, command):
    """The error says a file was given, what is expected, and which folder to give."""
    folder = _trials_off_zero(tmp_path, 1) / "T0"
    file = folder / "R_Torques.dat"
    assert cli.main([command[0], str(file), *command[1:]]) == 2
    err = capsys.readouterr().err
    assert f"{file} is a file; expected a trial folder holding R_Torques.dat and R_State.dat" \
        in err
    assert f"give {folder}, the trial folder" in err
    assert "or a rosbag2 bag (a folder holding metadata.yaml, or a .mcap / .db3 file)" in err


def test_any_file_given_for_a_trial_folder(tmp_path, capsys):
    notes = tmp_path / "notes.txt"
    notes.write_text("hello\n")
    assert cli.main(["encode", str(notes), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "notes.txt is a file; expected a trial folder" in err and "(give " not in err
    assert cli.main(["predict", str(tmp_path / "missing")]) == 2
    assert "missing not found; expected a trial folder" in capsys.readouterr().err


def _fake_replay(monkeypatch, verdicts: list[dict]) -> None:
    import rcbht_monitor.nodes.replay

    monkeypatch.setattr(rcbht_monitor.nodes.replay, "replay", lambda *a, **k: iter(verdicts))


REPLAYED = [  # as rcbht_monitor.nodes.verdicts.parse_status gives them
    {"trial": "D/T", "checkpoint": "approach", "verdict": "success", "p_failure": 0.1,
     "failure_class": None, "outcome": "success", "novelty": 0.8, "uncertain_reason": None,
     "latency_ms": 4.2, "complete": False, "flags": ["samples-lost:3", "state-late"]},
    {"trial": "D/T", "checkpoint": "rotation", "verdict": "failure", "p_failure": 0.7,
     "failure_class": "+x", "outcome": "uncertain", "novelty": 0.9,
     "uncertain_reason": "weak-evidence", "latency_ms": 4.6, "complete": True, "flags": []},
    {"trial": "D/T", "checkpoint": "end", "verdict": "failure", "p_failure": 0.9,
     "failure_class": "+x", "outcome": "failure", "novelty": 1.0, "uncertain_reason": None,
     "latency_ms": 5.0, "complete": True, "flags": []},
]


def test_replay_json_keeps_flags_and_complete(monkeypatch, capsys):
    import json

    _fake_replay(monkeypatch, REPLAYED)
    assert cli.main(["replay", "T", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["complete"], r["flags"]) for r in rows] == [
        (False, ["samples-lost:3", "state-late"]), (True, []), (True, [])]
    assert [(r["outcome"], r["uncertain_reason"]) for r in rows] == [
        ("success", None), ("uncertain", "weak-evidence"), ("failure", None)]


def test_replay_table_shows_flags(monkeypatch, capsys):
    _fake_replay(monkeypatch, REPLAYED)
    assert cli.main(["replay", "T"]) == 0
    first, second, third = capsys.readouterr().out.splitlines()
    assert first.endswith("[4.2 ms]  incomplete, flags: samples-lost:3; state-late")
    assert " uncertain " in second and "weak-evidence: leans failure  (+x)" in second
    assert " failure " in third and third.endswith("[5.0 ms]")


def test_evaluate_model_scores_the_bundle(data_dir, tmp_path, capsys):
    import json

    from rcbht_monitor.features.checkpoints import encode_trials
    from rcbht_monitor.learn.bundle import load_bundle

    trials = [data_dir / "SIM_HIRO_ONE_SA_SUCCESS" / "20160911-2207-SideApproach-S",
              data_dir / "SIM_HIRO_ONE_SA_ERROR_CHARAC" / "XX+x0.0074"]
    out = tmp_path / "scores"
    assert cli.main(["evaluate", *map(str, trials), "--model", "default", "--out", str(out),
                     "--quiet"]) == 0
    printed = capsys.readouterr().out
    metrics = json.loads((out / "metrics.json").read_text())
    bundle = load_bundle(None)
    assert metrics["model"]["sha256"] == bundle.file_sha256
    assert metrics["data"]["trials"] == 2
    verdicts = [bundle.predict_trial(et) for et in encode_trials(trials, bundle.config)]
    reached = {v["checkpoint"] for vs in verdicts for v in vs} - {"alarm"}
    assert set(metrics["checkpoints"]) == reached
    end = metrics["checkpoints"]["end"]
    assert (end["n"], end["success"], end["failure"]) == (2, 1, 1)
    wrong = sum((v["verdict"] == "failure") != (k == 1) for k, vs in enumerate(verdicts)
                for v in vs if v["checkpoint"] == "end")
    assert end["accuracy"] == 1 - wrong / 2
    for k, name in enumerate(("success", "failure")):
        alarmed = any(v["outcome"] == "failure" for v in verdicts[k])
        assert metrics["trials"][name]["alarmed"] == int(alarmed)
    assert "latched alarm per trial" in printed and f"wrote {out / 'metrics.json'}" in printed


def test_evaluate_model_without_out_prints_only(tmp_path, capsys):
    dataset = _trials_off_zero(tmp_path, 2)
    assert cli.main(["evaluate", str(dataset), "--model", "default", "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "success trials alarmed:" in printed and "failure trials alarmed: 0 of 0" in printed
    assert not list(tmp_path.rglob("metrics.json"))


def test_evaluate_model_excludes_protocol_and_protocols_need_out(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["evaluate", "D", "--model", "m", "--protocol", "cv"])
    assert exc.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err
    assert cli.main(["evaluate", "D"]) == 2
    assert "--out DIR is required with --protocol cv" in capsys.readouterr().err


def test_evaluate_model_outcome_overrides_the_dataset_names(tmp_path, capsys):
    import json

    dataset = _trials_off_zero(tmp_path, 2)
    out = tmp_path / "scores"
    assert cli.main(["evaluate", str(dataset), "--model", "default", "--outcome", "failure",
                     "--out", str(out), "--quiet"]) == 0
    trials = json.loads((out / "metrics.json").read_text())["trials"]
    assert (trials["success"]["n"], trials["failure"]["n"]) == (0, 2)
    capsys.readouterr()
    assert cli.main(["evaluate", str(dataset), "--outcome", "failure", "--out", str(out)]) == 2
    assert "--outcome applies to --model only" in capsys.readouterr().err


# ------------------------------------------------------------------------ bags and labels

SNAP = [("SIM_HIRO_ONE_SA_SUCCESS", 4), ("SIM_HIRO_ONE_SA_ERROR_CHARAC", 6)]


def _json(capsys, argv: list[str]) -> list[dict]:
    import json

    assert cli.main(argv) == 0, capsys.readouterr().err
    return [json.loads(line) for line in capsys.readouterr().out.splitlines()]


@pytest.mark.slow
def test_train_and_predict_on_labelled_bags_as_on_the_hiro_folders(data_dir, tmp_path, capsys):
    """A handful of real trials as two bags (MCAP and sqlite3, other topic names, states in
    capitals), labelled with the outcome and failure class their HIRO names give: the bundle
    trained on them gives the verdicts of the one trained on the folders."""
    from rcbht_monitor.io.bags import write_bag
    from rcbht_monitor.io.playback import playback_of
    from rcbht_monitor.io.sources import find_inputs, template_rows

    from helpers.bags import TOPICS, task_file
    from helpers.trials import pick

    trials = [t for ds, n in SNAP for t in pick(data_dir, ds, n)]
    task = task_file(tmp_path, topics=TOPICS)
    loud = [playback_of(t) for t in trials]
    for rp in loud:
        rp.state_at = {k: [s.upper() for s in v] for k, v in rp.state_at.items()}
    bags = tmp_path / "bags"
    write_bag(bags / "a", loud[:5], wrench_topic=TOPICS["wrench"], state_topic=TOPICS["state"],
              start=1.7e9)
    write_bag(bags / "b", loud[5:], storage="sqlite3", wrench_topic=TOPICS["wrench"],
              state_topic=TOPICS["state"], start=1.8e9)
    labels = tmp_path / "LABELS.csv"
    rows = template_rows(find_inputs([t.path for t in trials], task), tmp_path)
    names = [f"bags/a#{k}" for k in range(1, 6)] + [f"bags/b#{k}" for k in range(1, 6)]
    labels.write_text("trial,outcome,failure_class\n" + "".join(
        f"{n},{o},{f or ''}\n" for n, (_, o, f) in zip(names, rows)))
    fast = ["--no-search", "--no-anytime", "--quiet"]
    assert cli.main(["train", *map(str, (t.path for t in trials)), "-o",
                     str(tmp_path / "hiro.npz"), *fast]) == 0
    assert cli.main(["train", "--task", str(task.path), "--labels", str(labels), "-o",
                     str(tmp_path / "bags.npz"), *fast]) == 0
    out = capsys.readouterr()
    assert "failure patterns: " in out.out and "these decide success-only" in out.err
    want = _json(capsys, ["predict", *map(str, (t.path for t in trials)), "--model",
                          str(tmp_path / "hiro.npz"), "--json"])
    got = _json(capsys, ["predict", str(bags), "--task", str(task.path), "--model",
                         str(tmp_path / "bags.npz"), "--json"])
    ids = dict(zip((t.id for t in trials), names))  # bags/a#1: dataset bags, trial a#1
    assert [v["trial"] for v in got] == [ids[v["trial"]] for v in want]
    for g, w in zip(got, want):
        assert (g["checkpoint"], g["verdict"], g["failure_class"]) == \
            (w["checkpoint"], w["verdict"], w["failure_class"])
        assert g["decision"] == w["decision"]
        if w["decision"] == "supervised":  # a success-only score is calibrated across
            # recording groups: the folders' sessions, the bags here (docs/first-day.md)
            assert g["p_failure"] == pytest.approx(w["p_failure"], abs=1e-6)
    # --labels alone gives the same trials to predict; evaluate --model scores them
    assert _json(capsys, ["predict", "--task", str(task.path), "--labels", str(labels),
                          "--model", str(tmp_path / "bags.npz"), "--json"]) == got
    assert cli.main(["evaluate", "--model", str(tmp_path / "bags.npz"), "--task",
                     str(task.path), "--labels", str(labels), "--quiet"]) == 0
    assert "on 10 trials" in capsys.readouterr().out


def test_labels_template_and_training_errors(tmp_path, capsys):
    from rcbht_monitor.io.synthetic import synthetic_trial, write_trial

    from helpers.bags import cell_bag, cell_task, synthetic_trials

    task = cell_task(tmp_path)
    cell_bag(tmp_path / "bags" / "run1", synthetic_trials())
    write_trial(synthetic_trial("success", seed=5, duration=2.0),
                tmp_path / "SYN_SUCCESS" / "T5")
    out = tmp_path / "LABELS.csv"
    argv = ["labels", str(tmp_path / "bags"), str(tmp_path / "SYN_SUCCESS"), "--task",
            str(task.path), "-o", str(out)]
    assert cli.main(argv) == 0
    assert "4 trials, 1 outcomes prefilled" in capsys.readouterr().out
    assert out.read_text() == ("trial,outcome,failure_class\nbags/run1#1,,\nbags/run1#2,,\n"
                               "bags/run1#3,,\nSYN_SUCCESS/T5,success,\n")
    assert cli.main(argv) == 2
    assert "LABELS.csv exists; give a new file name" in capsys.readouterr().err
    model = str(tmp_path / "m.npz")
    train = ["train", "--task", str(task.path), "-o", model, "--no-search", "--no-anytime",
             "--quiet"]
    assert cli.main([*train, "--labels", str(out)]) == 2
    assert "LABELS.csv line 2 (bags/run1#1): no outcome; write success or failure" in \
        capsys.readouterr().err
    out.write_text("trial,outcome\nbags/run1#1,success\nbags/run1#3,success\n")
    assert cli.main([*train, "--labels", str(out)]) == 2
    assert "a success-only bundle (no failure labelled) needs at least 3 successes; got 2" \
        in capsys.readouterr().err
    assert cli.main([*train, "--labels", str(out), str(tmp_path / "bags")]) == 2
    assert "found but not labelled" in capsys.readouterr().err
    assert cli.main(train) == 2
    assert "give trial folders, datasets or bags, or --labels LABELS.csv" in \
        capsys.readouterr().err
    with out.open("a") as fh:
        fh.write("bags/run1#2,failure\n")
    assert cli.main([*train, "--labels", str(out)]) == 0
    printed, err = capsys.readouterr()
    assert "a checkpoint needs 3 trials of each class reaching it; these fall back to the " \
           "end classifier: Reach (2 successes, 1 failures reach it); Turn (2 successes, " \
           "0 failures reach it)" in err
    assert "trained on 3 trials" in printed
