"""Trial-file faults: state files, malformed files, missing torques; a long idle trial in
bounded memory."""

from __future__ import annotations

import gc
import io
import tracemalloc
from contextlib import redirect_stderr
from pathlib import Path

import pytest

from rcbht_monitor import cli
from rcbht_monitor.io.loading import load_playback
from rcbht_monitor.io.trials import TrialFormatError, load_trial
from rcbht_monitor.online.segmenter import SegmenterCore
from rcbht_monitor.taxonomy import load_task

from helpers.chain import REAL_LONG, SIM_S, Chain, deliver, offline, publish

STATES = load_task().states


def _copy_trial(src: Path, root: Path, name: str, states: str | None,
                state_file: str = "R_State.dat", crlf: bool = False) -> Path:
    folder = root / "SYN_SUCCESS" / name
    folder.mkdir(parents=True)
    data = (src / "R_Torques.dat").read_bytes()
    if crlf:
        data = data.replace(b"\r\n", b"\n").replace(b"\n", b"\r\n")
    (folder / "R_Torques.dat").write_bytes(data)
    if states is not None:
        text = states.replace("\n", "\r\n") if crlf else states
        (folder / state_file).write_bytes(text.encode())
    return folder


def _online_replay(bundle, folder: Path) -> list[tuple]:
    """The folder as the wrench_player publishes it (load_playback) through the cores."""
    chain = Chain(bundle)
    deliver(chain, publish(load_playback(folder)))
    return chain.keys()


_STATES = "0.0\n3.77\n8.34\n9.03\n"


@pytest.mark.parametrize("case, states, state_file, code, checkpoints", [
    ("missing", None, "R_State.dat", "no-state-file", ["approach", "end"]),
    ("empty", "", "R_State.dat", "empty-state-file", ["approach", "end"]),
    ("state-dat", _STATES, "State.dat", "state-dat", [*STATES, "end"]),
    ("crlf", _STATES, "R_State.dat", "state-format", [*STATES, "end"]),
    pytest.param("non-monotonic", "0.0\n8.34\n3.77\n9.03\n", "R_State.dat",
                 "state-not-monotonic", None),
])
def test_state_file_faults_warn_with_defined_result(data_dir, bundle, tmp_path, case, states,
                                                    state_file, code, checkpoints):
    src = data_dir / SIM_S
    folder = _copy_trial(src, tmp_path, case, states, state_file, crlf=case == "crlf")
    trial = load_trial(folder)
    assert code in {w.code for w in trial.warnings}
    want = offline(bundle, trial)
    if checkpoints is not None:
        assert [w[0] for w in want] == checkpoints
    if case in ("state-dat", "crlf"):  # the same trial as the original
        assert [w[1:] for w in want] == [w[1:] for w in offline(bundle, load_trial(src))]
    assert _online_replay(bundle, folder) == want


def test_both_state_files_r_state_wins(data_dir, bundle, tmp_path):
    folder = _copy_trial(data_dir / SIM_S, tmp_path, "both", _STATES)
    (folder / "State.dat").write_text("0.0\n1.0\n")
    trial = load_trial(folder)
    assert trial.state_entries == [0.0, 3.77, 8.34, 9.03]
    assert "state-dat" not in {w.code for w in trial.warnings}


@pytest.mark.parametrize("file, content, match", [
    ("State.dat", "0.0\n3.77\nrotation\n", r"State.dat:3: not a time"),
    ("R_State.dat", "0.0\n3.77 8.34\n", r"R_State.dat:2: not a time"),  # two columns
    ("R_State.dat", "0.0\r\n3.77\r\n8.34\r\nx9.03\r\n", r"R_State.dat:4: not a time"),
    ("R_Torques.dat", "t Fx Fy Fz Mx My Mz\n0 1 2 3 4 5 6\n", r"R_Torques.dat:1: non-numeric"),
    ("R_Torques.dat", "0 1 2 3 4 5 6\r\n0.005 1 2 3 4 5 6\r\n0.01 1 2 3 4 5 6 7\r\n",
     r"R_Torques.dat:3: expected 7 columns"),
    ("R_Torques.dat", "0,1,2,3,4,5,6\n", r"R_Torques.dat:1: expected 7 columns"),
])
def test_malformed_files_name_file_and_line(tmp_path, file, content, match):
    folder = tmp_path / "SYN_SUCCESS" / "bad"
    folder.mkdir(parents=True)
    (folder / "R_Torques.dat").write_text("0 1 2 3 4 5 6\n0.005 1 2 3 4 5 6\n")
    (folder / file).write_bytes(content.encode())
    with pytest.raises(TrialFormatError, match=match):
        load_trial(folder)
    with pytest.raises(TrialFormatError, match=match):
        load_playback(folder)  # the player refuses it the same way


def test_nan_state_time_is_an_error_or_warning(data_dir, tmp_path):
    folder = _copy_trial(data_dir / SIM_S, tmp_path, "nan", "0.0\nnan\n8.34\n9.03\n")
    try:
        trial = load_trial(folder)
    except TrialFormatError as exc:
        assert "R_State.dat:2" in str(exc)
        return
    assert any("nan" in w.message.lower() for w in trial.warnings), trial.warnings


def test_zero_length_first_state(data_dir, bundle, tmp_path):
    folder = _copy_trial(data_dir / SIM_S, tmp_path, "zero", "0.0\n0.0\n3.77\n")
    trial = load_trial(folder)
    assert "state-zero-length" in {w.code for w in trial.warnings}
    want = offline(bundle, trial)
    assert want[-1][0] == "end"
    assert _online_replay(bundle, folder) == want


def test_five_entry_state_file(data_dir, bundle, tmp_path):
    folder = _copy_trial(data_dir / SIM_S, tmp_path, "five", _STATES + "9.5\n")
    trial = load_trial(folder)
    assert trial.intervals()[-1][0] == "mating"
    assert offline(bundle, trial) == _online_replay(bundle, folder)


def test_folder_without_torques_player_and_cli(tmp_path, capsys):
    """load_trial/find_trials are covered in test_trials; here the player and the CLI."""
    folder = tmp_path / "SYN_SUCCESS" / "T"
    folder.mkdir(parents=True)
    (folder / "R_State.dat").write_text(_STATES)
    with pytest.raises(FileNotFoundError, match=r"no trials under .*SYN_SUCCESS/T \(holding "
                       r"R_State.dat\): looked for trial folders with R_Torques.dat"):
        load_playback(folder)
    assert cli.main(["predict", str(folder)]) == 2
    assert f"no trials under {folder} (holding R_State.dat)" in capsys.readouterr().err
    assert cli.main(["predict", str(folder.parent)]) == 2  # a dataset: the skip names the file
    assert "skipped: no R_Torques.dat (found: R_State.dat)" in capsys.readouterr().err


def test_cli_predict_reports_bad_trial_without_traceback(tmp_path):
    """A malformed trial through `rcbht predict`: exit 2 and the file:line message."""
    folder = tmp_path / "SYN_SUCCESS" / "bad"
    folder.mkdir(parents=True)
    (folder / "R_Torques.dat").write_text("0 1 2 3 4 5 6\n0.005 1 2 3 4 5\n")
    err = io.StringIO()
    with redirect_stderr(err):
        assert cli.main(["predict", str(folder)]) == 2
    assert "R_Torques.dat:2: expected 7 columns" in err.getvalue()


def test_long_idle_trial_streams_in_bounded_memory(data_dir, bundle):
    """73 s trial, idle after 11.7 s, sample by sample: the encoder's pending chunk, the
    reorder queue and the held announcements stay small, and memory grows with the closed
    primitives only, not with the samples."""
    trial = load_trial(data_dir / REAL_LONG)
    assert trial.t_end > 70 and trial.reached_states()[-1][1] < 12
    seg = SegmenterCore(bundle.config)
    events = publish(trial)
    n = sum(ev[0] == "wrench" for ev in events)
    w = bundle.config.window

    def feed(ev):
        if ev[0] == "wrench":
            seg.wrench(ev[1], ev[2], ev[3], ev[4])
        elif ev[0] == "state":
            seg.state(ev[1], ev[2])
        else:
            seg.set_trial_name(ev[1], ev[2])
        if seg.trial is not None and ev[0] == "wrench":
            assert len(seg.trial.encoder._pend_t) < w
            assert len(seg.queue) <= seg.reorder and not seg.pending

    def closed() -> int:
        return sum(seg.trial.encoder.closed_count().values())

    half = next(i for i, ev in enumerate(events) if ev[0] == "wrench" and ev[4] == n // 2)
    for ev in events[:60]:
        feed(ev)
    gc.collect()
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        c0 = closed()
        for ev in events[60:half]:
            feed(ev)
        cur1, peak1 = tracemalloc.get_traced_memory()
        c1 = closed()
        tracemalloc.reset_peak()
        for ev in events[half:-1]:
            feed(ev)
        cur2, peak2 = tracemalloc.get_traced_memory()
        c2 = closed()
    finally:
        tracemalloc.stop()
    grow1, grow2 = cur1 - base, cur2 - cur1
    assert peak2 - base <= 2 * (peak1 - base), (peak1 - base, peak2 - base)
    assert grow2 <= 2 * grow1, (grow1, grow2)
    per_sample = (grow2 - 400 * (c2 - c1)) / (n - n // 2)  # beyond ~210 B per primitive
    assert per_sample < 8, (grow2, c2 - c1, per_sample)
    assert grow1 <= 400 * (c1 - c0) + 200_000, (grow1, c1 - c0)  # (+ Approach buffers)
    end = seg.state("end")
    assert [m["checkpoint"] for m in end if m["kind"] == "checkpoint"] == ["mating", "end"]


def test_long_idle_trial_online_equals_offline(data_dir, bundle):
    trial = load_trial(data_dir / REAL_LONG)
    chain = Chain(bundle)
    deliver(chain, publish(trial))
    assert chain.keys() == offline(bundle, trial)
    assert all(v["complete"] for v in chain.verdicts)
