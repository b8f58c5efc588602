"""Every command on every input kind, by one loader (rcbht_monitor/io/loading.py): a trial
folder, a bag folder, a bag file (.mcap / .db3), ``BAG#n``, on a task of its own
(press_fit_demo: other states, topics and rate); and the errors when nothing is found."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rcbht_monitor import cli
from rcbht_monitor.io.synthetic import press_fit_trial, write_trial

from conftest import next_domain

pytestmark = pytest.mark.slow  # make test-fast leaves it to make test


STATES = ("Reach", "PressFit", "Release")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    """The demo task (two sessions of 4 trials: an MCAP and a sqlite3 bag), a model trained
    on it, a trial folder of the task, a one-trial bag converted from ``session-1#3``, and
    a labels file naming each input kind."""
    root = tmp_path_factory.mktemp("inputs")
    demo = root / "demo"
    assert cli.main(["demo-task", str(demo), "--trials", "4"]) == 0
    task = demo / "task.yaml"
    folder = write_trial(press_fit_trial("failure", seed=7), demo / "PRESS_FIT_ERROR" / "T7")
    one = demo / "one"
    assert cli.main(["convert", f"{demo}/bags/session-1#3", "-o", str(one), "--task",
                     str(task)]) == 0
    labels = demo / "all.csv"
    labels.write_text((demo / "labels.csv").read_text() +
                      "PRESS_FIT_ERROR/T7,failure,\none,failure,\n")
    model = demo / "model.npz"
    assert cli.main(["train", "--task", str(task), "--labels", str(labels), "-o", str(model),
                     "--no-search", "--quiet"]) == 0
    return {"task": task, "model": model, "labels": labels, "folder": folder,
            "bag": demo / "bags" / "session-1", "one": one,
            "mcap": one / "one_0.mcap", "db3": demo / "bags" / "session-2" / "session-2_0.db3",
            "bag#n": Path(f"{demo}/bags/session-1#3"), "db3#n": Path(f"{demo}/bags/session-2/"
                                                                      "session-2_0.db3#2")}


ONE_TRIAL = ["folder", "one", "mcap", "bag#n", "db3#n"]  # what plot, encode, convert take
MANY = ["folder", "bag", "db3", "bag#n"]  # what every other command takes


def _run(capsys, argv: list[str]) -> tuple[int, str, str]:
    capsys.readouterr()
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _predict(capsys, inputs, *paths) -> list[dict]:
    code, out, err = _run(capsys, ["predict", "--json", "--task", inputs["task"], "--model",
                                   inputs["model"], *paths])
    assert code == 0, err
    return [json.loads(line) for line in out.splitlines()]


@pytest.mark.parametrize("kind", ONE_TRIAL)
def test_encode_takes_every_kind_of_one_trial(inputs, kind, tmp_path, capsys):
    code, out, err = _run(capsys, ["encode", inputs[kind], "--task", inputs["task"], "--out",
                                   tmp_path, "--format", "json"])
    assert code == 0, err
    enc = json.loads((tmp_path / "encoding.json").read_text())
    states = [s["name"] for s in enc["states"]]
    assert states and set(states) <= set(STATES)


@pytest.mark.parametrize("kind", ONE_TRIAL)
def test_plot_takes_every_kind_of_one_trial(inputs, kind, tmp_path, capsys):
    png = tmp_path / "t.png"
    code, out, err = _run(capsys, ["plot", inputs[kind], "--task", inputs["task"], "--model",
                                   inputs["model"], "-o", png])
    assert code == 0, err
    assert png.read_bytes()[:4] == b"\x89PNG" and "wrote" in out


@pytest.mark.parametrize("kind", ONE_TRIAL)
def test_convert_takes_every_kind_and_reads_back_the_same_verdicts(inputs, kind, tmp_path,
                                                                    capsys):
    bag = tmp_path / "conv"
    code, out, err = _run(capsys, ["convert", inputs[kind], "--task", inputs["task"], "-o",
                                   bag])
    assert code == 0, err
    assert "/ft/wrench, /cell/state, /rcbht/trial" in out  # the task's topics

    def verdicts(path) -> list[tuple]:
        return [(v["checkpoint"], v["outcome"], round(v["p_failure"], 3))
                for v in _predict(capsys, inputs, path)]

    assert verdicts(bag) == verdicts(inputs[kind])


def test_a_bag_trial_plot_shows_states_outcomes_p_failure_and_the_alarm(inputs):
    from rcbht_monitor.io.loading import load_trial_input
    from rcbht_monitor.learn.bundle import load_bundle
    from rcbht_monitor.taxonomy import load_config
    from rcbht_monitor.viz.trial import trial_figure

    cfg = load_config(None, inputs["task"])
    bundle = load_bundle(inputs["model"], inputs["task"])
    trial = load_trial_input(inputs["bag#n"], cfg.task)
    texts = [t.get_text() for t in trial_figure(trial, bundle=bundle, config=cfg).findobj(
        lambda a: hasattr(a, "get_text"))]
    marks = {"success": "✓", "failure": "✗", "uncertain": "?"}
    verdicts = bundle.predict_trial(trial)
    for v in verdicts:
        if v["checkpoint"] in STATES:
            assert (f"{v['checkpoint']} {marks[v['outcome']]} {v['outcome']} "
                    f"p={v['p_failure']:.3f}") in texts
    monitor = next(t for t in texts if t.startswith("monitor: model.npz"))
    end = verdicts[-1]
    assert f"end verdict {end['outcome']} (p_failure {end['p_failure']:.3f})" in monitor
    alarm = next((v for v in verdicts if v["checkpoint"] == "alarm"), None)
    assert (f"anytime alarm at t = {alarm['t']:.2f} s" if alarm else "no anytime alarm") \
        in monitor
    assert any(t.startswith("Fx [N]") for t in texts)  # the wrench, one panel per axis


def test_plot_without_model_uses_the_shipped_one_only_for_its_task(inputs, tmp_path, capsys):
    code, _, err = _run(capsys, ["plot", inputs["bag#n"], "--task", inputs["task"], "-o",
                                 tmp_path / "t.png"])
    assert code == 0
    assert "no verdicts: the shipped model is of task 'hiro_snap', not 'press_fit_demo' " \
           "(give --model MODEL trained for it)" in err
    hiro = write_trial(press_fit_trial("success", seed=3, rate=200.0), tmp_path / "S" / "T")
    code, _, err = _run(capsys, ["plot", hiro, "-o", tmp_path / "h.png"])
    assert code == 0 and "no verdicts" not in err


@pytest.mark.parametrize("kind", MANY)
def test_predict_and_labels_take_every_kind(inputs, kind, tmp_path, capsys):
    got = _predict(capsys, inputs, inputs[kind])
    assert {v["checkpoint"] for v in got} <= {*STATES, "end", "alarm"}
    n = 1 if kind in ("folder", "bag#n") else 4
    assert len({v["trial"] for v in got}) == n
    code, out, err = _run(capsys, ["labels", inputs[kind], "--task", inputs["task"], "-o",
                                   tmp_path / "l.csv"])
    assert code == 0, err
    assert len((tmp_path / "l.csv").read_text().splitlines()) == 1 + n


def _mixed(inputs) -> list:
    """One input of each kind (the labels file labels them all)."""
    return [inputs["folder"], inputs["bag"], inputs["db3"], Path(f"{inputs['one']}#1"),
            "--labels", inputs["labels"], "--task", inputs["task"]]


def test_train_and_calibrate_take_every_kind_at_once(inputs, tmp_path, capsys):
    code, out, err = _run(capsys, ["train", *_mixed(inputs), "-o", tmp_path / "m.npz",
                                   "--no-search", "--no-anytime", "--quiet"])
    assert code == 0, err
    assert "trained on 10 trials" in out
    code, out, err = _run(capsys, ["calibrate", *_mixed(inputs), "-o", tmp_path / "cal.yaml"])
    assert code == 0, err
    assert (tmp_path / "cal.yaml").is_file()


@pytest.mark.parametrize("protocol", ["thesis", "cv", "session", "boundary", "operator",
                                      "anytime", "all"])
def test_evaluate_takes_every_kind_with_every_protocol(inputs, protocol, tmp_path, capsys):
    code, out, err = _run(capsys, ["evaluate", *_mixed(inputs), "--protocol", protocol,
                                   "--out", tmp_path, "--repeats", "1", "--repetitions", "2",
                                   "--no-search", "--quiet"])
    assert code == 0, err
    report = tmp_path / ("anytime.md" if protocol == "anytime" else "report.md")
    assert "10 trials" in report.read_text() or protocol == "anytime"
    if protocol in ("session", "operator", "all"):  # each bag is a session
        assert "`ALL:session-1`" in report.read_text()


def test_evaluate_model_takes_every_kind(inputs, capsys):
    code, out, err = _run(capsys, ["evaluate", "--model", inputs["model"], *_mixed(inputs),
                                   "--quiet"])
    assert code == 0, err
    assert "on 10 trials" in out


def test_replay_and_the_player_take_every_kind_as_predicted(inputs, capsys):
    pytest.importorskip("rclpy")
    from rcbht_monitor.nodes.replay import replay

    paths = [inputs["folder"], inputs["one"], inputs["mcap"], inputs["bag#n"]]
    want = [(v["trial"], v["checkpoint"], v["verdict"], round(v["p_failure"], 6))
            for p in paths for v in _predict(capsys, inputs, p)]
    got = [(v["trial"], v["checkpoint"], v["verdict"], round(v["p_failure"], 6))
           for v in replay([str(p) for p in paths], str(inputs["model"]), rate=4.0,
                           domain=next_domain(), task=str(inputs["task"]))]
    assert sorted(got) == sorted(want)


# ------------------------------------------------------------------------------ errors

LOOKED = ("looked for trial folders with R_Torques.dat + R_State.dat, bag directories with "
          "metadata.yaml, .mcap / .db3 files")


@pytest.mark.parametrize("command", [["predict"], ["labels", "-o", "L.csv"],
                                     ["train", "-o", "M.npz"], ["evaluate", "--out", "E"],
                                     ["evaluate", "--model", "default"],
                                     ["calibrate", "-o", "c.yaml"],
                                     ["plot", "-o", "x.png"], ["encode", "--out", "O"],
                                     ["convert", "-o", "B"], ["replay"]])
def test_nothing_found_names_the_path_and_what_would_count(tmp_path, capsys, command):
    empty = tmp_path / "empty"
    (empty / "notes").mkdir(parents=True)
    argv = [command[0], empty, *[a if a[0] == "-" or a == "default" else tmp_path / a
                                 for a in command[1:]]]
    code, _, err = _run(capsys, argv)
    assert code == 2
    assert f"no trials under {empty} (holding notes): {LOOKED}" in err


def test_one_trial_commands_say_how_to_pick_one(inputs, tmp_path, capsys):
    for path, says in ((inputs["bag"], f"holds 4 trials; give one as {inputs['bag']}#1 .. "
                                       f"{inputs['bag']}#4"),
                       (inputs["folder"].parent.parent / "bags", "holds 8 trials; give one "
                                                                 "trial folder"),
                       (Path(f"{inputs['bag']}#5"), "the bag holds 4 trial(s), numbered "
                                                    "from 1"),
                       (Path(f"{inputs['labels']}#1"), "#1 selects the n-th trial of a "
                                                       "rosbag2 bag, and")):
        code, _, err = _run(capsys, ["plot", path, "--task", inputs["task"], "-o",
                                     tmp_path / "x.png"])
        assert code == 2 and says in err, err


def test_the_player_names_what_it_did_not_find(tmp_path, ros):
    from rclpy.parameter import Parameter

    from rcbht_monitor.nodes.wrench_player import WrenchPlayer

    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"no trials under .*empty \(holding nothing\)"):
        WrenchPlayer(context=ros.context, parameter_overrides=[
            Parameter("trial", value=str(tmp_path / "empty"))])


def test_a_bag_file_names_the_trials_of_its_bag_folder(inputs, capsys):
    """``<bag>/<bag>_0.db3#2`` is ``<bag>#2``: one trial, one name, one labels row."""
    by_file = _predict(capsys, inputs, inputs["db3#n"])
    by_folder = _predict(capsys, inputs, f"{inputs['db3'].parent}#2")
    assert {v["trial"] for v in by_file} == {"bags/session-2#2"} and by_file == by_folder


def test_plot_labels_give_the_trial_its_outcome(inputs):
    """``rcbht plot --labels``: the trial's label (the figure's title) from the labels file."""
    truth = dict(r.split(",")[:2] for r in inputs["labels"].read_text().splitlines()[1:])
    for path, row in ((inputs["db3#n"], "bags/session-2#2"), (inputs["bag#n"],
                                                              "bags/session-1#3")):
        args = cli.build_parser().parse_args(["plot", str(path), "--task", str(inputs["task"]),
                                              "--labels", str(inputs["labels"]), "-o", "x"])
        assert cli._load(args).outcome == truth[row]
