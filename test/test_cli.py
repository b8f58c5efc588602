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
    assert ("or a dataset folder" in err) == (command[0] in ("predict", "train"))
    assert ("or a rosbag2 bag" in err) == (command[0] in ("replay", "convert", "predict",
                                                           "train"))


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
     "failure_class": None, "latency_ms": 4.2, "complete": False,
     "flags": ["samples-lost:3", "state-late"]},
    {"trial": "D/T", "checkpoint": "end", "verdict": "failure", "p_failure": 0.9,
     "failure_class": "+x", "latency_ms": 5.0, "complete": True, "flags": []},
]


def test_replay_json_keeps_flags_and_complete(monkeypatch, capsys):
    import json

    _fake_replay(monkeypatch, REPLAYED)
    assert cli.main(["replay", "T", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["complete"], r["flags"]) for r in rows] == [
        (False, ["samples-lost:3", "state-late"]), (True, [])]


def test_replay_table_shows_flags(monkeypatch, capsys):
    _fake_replay(monkeypatch, REPLAYED)
    assert cli.main(["replay", "T"]) == 0
    first, second = capsys.readouterr().out.splitlines()
    assert first.endswith("[4.2 ms]  incomplete, flags: samples-lost:3; state-late")
    assert second.endswith("[5.0 ms]")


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
        alarmed = any(v["verdict"] == "failure" for v in verdicts[k])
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
