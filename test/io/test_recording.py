"""The trial recorder's core without ROS: messages in (out of order across the topics, as DDS
delivers them), one bag per trial split by the bag reader's rule, LABELS.csv rows, live
labels and their rejections, a stop mid-trial."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from rcbht_monitor.io.bags import STATE_TYPE, WRENCH_TYPE, _typestore, read_bag_trials
from rcbht_monitor.io.labels import read_labels
from rcbht_monitor.io.recording import STATE, WRENCH, LabelRejectedError, TrialRecorder, parse_label
from rcbht_monitor.io.sources import find_inputs

from helpers.bags import CELL_STATES, TOPICS, cell_task

T0 = 1_700_000_000 * 10**9
STORE = _typestore()


class Clock:
    now = 100.0

    def __call__(self) -> float:
        return self.now


def _wrench(ns: int, value: float) -> bytes:
    ty = STORE.types
    vec = ty["geometry_msgs/msg/Vector3"]
    sec, nsec = divmod(ns, 10**9)
    msg = ty[WRENCH_TYPE](
        header=ty["std_msgs/msg/Header"](stamp=ty["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=nsec), frame_id="ft"),
        wrench=ty["geometry_msgs/msg/Wrench"](force=vec(x=value, y=0.0, z=0.0),
                                              torque=vec(x=0.0, y=0.0, z=-value)))
    return bytes(STORE.serialize_cdr(msg, WRENCH_TYPE))


def _state(text: str) -> bytes:
    return bytes(STORE.serialize_cdr(STORE.types[STATE_TYPE](data=text), STATE_TYPE))


def _stream(plan: list[tuple[str, int]], period: int = 1_000_000) -> list[tuple]:
    """``(kind, ns, bytes, text)`` messages: per ``(state, n)`` of the plan the state message,
    then n samples (1 kHz); a state ``None``: n samples outside any state message."""
    out, ns = [], T0
    for state, n in plan:
        if state is not None:
            out.append((STATE, ns - 1000, _state(state), state))
        for _ in range(n):
            out.append((WRENCH, ns, _wrench(ns, ns / 1e9 % 100), None))
            ns += period
    return out


def _recorder(tmp_path, clock=None, **kw):
    task = cell_task(tmp_path)
    rec = TrialRecorder(tmp_path / "rec", task, TOPICS["wrench"], TOPICS["state"],
                        clock=clock or Clock(), **kw)
    return rec, task


def _feed(rec, msgs, swap: bool = False) -> None:
    """Feed the messages; ``swap``: each state arrives after the sample published after it."""
    msgs = list(msgs)
    if swap:
        for i in range(len(msgs) - 1):
            if msgs[i][0] == STATE and msgs[i + 1][0] == WRENCH:
                msgs[i], msgs[i + 1] = msgs[i + 1], msgs[i]
    for m in msgs:
        rec.take(*m)
        rec.clock.now += 0.001
        rec.tick()


def _rows(rec) -> list[list[str]]:
    with rec.csv.open(newline="") as fh:
        return list(csv.reader(fh))


def test_one_bag_per_trial_split_as_the_bag_reader_splits(tmp_path):
    rec, task = _recorder(tmp_path)
    plan = [(None, 5), ("REACH", 20), (" turn ", 30), ("Push", 10), ("done", 0), (None, 7),
            ("Reach", 15), ("abort", 0), ("Reach", 12), ("Turn", 9), ("Reach", 11)]
    msgs = _stream(plan)
    _feed(rec, msgs, swap=True)  # states overtaken by their first samples on the way
    rec.stop()  # during the last trial
    bags = sorted(p for p in rec.out.iterdir() if p.is_dir())
    assert [b.name for b in bags] == [r.bag.name for r in rec.finished] and len(bags) == 4
    assert all(b.name.startswith("trial-2023") for b in bags)  # named by the start time
    assert all((b / f"{b.name}_0.mcap").is_file() for b in bags)
    got = [read_bag_trials(b, task)[0] for b in bags]
    assert [len(g) for g in got] == [1, 1, 1, 1]  # each bag: exactly its trial
    assert [g[0].state_names for g in got] == [("Reach", "Turn", "Push"), ("Reach",),
                                               ("Reach", "Turn"), ("Reach",)]
    assert [len(g[0].t) for g in got] == [60, 15, 21, 11]
    assert [r.samples for r in rec.finished] == [60, 15, 21, 11]
    # the same samples, stamps and states as the whole stream split by the bag reader
    whole = rec.out.parent / "whole"
    from rcbht_monitor.io.bags import add_topics, open_bag

    writer = open_bag(whole)
    cw, cs = add_topics(writer, TOPICS["wrench"], TOPICS["state"])
    for kind, ns, data, _ in msgs:
        writer.write(cw if kind == WRENCH else cs, ns, data)
    writer.close()
    want, _ = read_bag_trials(whole, task)
    for (g,), w in zip(got, want):
        assert np.array_equal(g.wrench, w.wrench) and np.array_equal(g.t, w.t)
        assert g.state_entries == w.state_entries and g.state_names == w.state_names
    assert rec.counts["outside"] == 12  # the samples before and between the trials
    # LABELS.csv: one row per bag, outcome empty, how each ended
    rows = _rows(rec)
    assert rows[0] == ["trial", "outcome", "failure_class", "note"]
    assert [r[:3] for r in rows[1:]] == [[b.name, "", ""] for b in bags]
    assert [r[3] for r in rows[1:]] == ["", "", "ended by Reach (the next trial)",
                                        "incomplete: the recorder stopped during Reach"]
    assert [r.complete for r in rec.finished] == [True, True, True, False]
    assert len(find_inputs([], task, read_labels(rec.csv))) == 4  # the labels reader agrees


def test_the_idle_timeout_ends_a_trial_when_samples_stop_arriving(tmp_path):
    rec, task = _recorder(tmp_path)
    _feed(rec, _stream([("Reach", 10), ("Turn", 10)]))
    rec.clock.now += 0.9
    rec.tick()
    assert rec.running
    rec.clock.now += 0.2  # 1.1 s since the last sample arrived (idle_timeout 1 s)
    rec.tick()
    assert not rec.running and rec.finished[0].note == \
        "ended by the idle timeout (1 s without a sample)"
    (trial,), _ = read_bag_trials(rec.finished[0].bag, task)
    assert len(trial.t) == 20


def test_live_labels_fill_in_the_last_trial_once(tmp_path):
    rec, task = _recorder(tmp_path)
    with pytest.raises(LabelRejectedError, match="no trial has ended yet"):
        rec.label("success")
    _feed(rec, _stream([("Reach", 10), ("done", 0), ("Reach", 10), ("done", 0),
                        ("Reach", 5)]))
    rec.clock.now += 0.5  # past the reorder window, within the idle timeout
    rec.tick()
    first, second = (r.row for r in rec.finished)
    assert rec.running  # a third trial runs: the label is for the last that ended
    assert rec.label(" Failure : jammed ").row == second
    with pytest.raises(LabelRejectedError, match=f"{second} is labelled 'failure:jammed' already"):
        rec.label("success")
    for bad in ("succes", "success:x", "failure:", "", "failure:" + "x" * 65):
        with pytest.raises(LabelRejectedError) as e:
            rec.label(bad)
        assert e.value.reason == "malformed"
    rec.stop()
    third = rec.finished[-1].row
    rows = {r[0]: r for r in _rows(rec)[1:]}
    assert rows[first][1:3] == ["", ""] and rows[second][1:3] == ["failure", "jammed"]
    # filled in by hand between two changes: kept, and not overwritten by a label
    text = rec.csv.read_text().replace(f"{third},,", f"{third},success,")
    rec.csv.write_text(text)
    with pytest.raises(LabelRejectedError, match="labelled 'success' in .*LABELS.csv already"):
        rec.label("failure")
    labels = {lb.text: (lb.outcome, lb.failure_class) for lb in read_labels(rec.csv).rows}
    assert labels == {first: (None, None), second: ("failure", "jammed"),
                      third: ("success", None)}


def test_parse_label():
    assert parse_label("success") == ("success", None)
    assert parse_label("FAILURE:+x-y") == ("failure", "+x-y")


def test_nothing_is_overwritten(tmp_path):
    clock = Clock()
    rec, _ = _recorder(tmp_path, clock)
    msgs = _stream([("Reach", 10), ("done", 0)])
    _feed(rec, msgs)
    clock.now += 1
    rec.tick()
    # a second session in the same folder, the same start time: a new name, rows appended
    rec2, _ = _recorder(tmp_path, clock)
    _feed(rec2, msgs)
    clock.now += 1
    rec2.tick()
    names = [r[0] for r in _rows(rec2)[1:]]
    assert len(names) == 2 and names[1] == names[0] + "-2"
    assert {p.name for p in rec2.out.iterdir()} == {*names, "LABELS.csv"}
    Path(tmp_path / "other").mkdir()
    (tmp_path / "other" / "LABELS.csv").write_text("name,value\n")
    with pytest.raises(ValueError, match="is no labels file"):
        TrialRecorder(tmp_path / "other", cell_task(tmp_path), "/w", "/s")


def test_a_trial_without_samples_leaves_no_bag(tmp_path):
    rec, _ = _recorder(tmp_path)
    _feed(rec, _stream([("Reach", 0), ("done", 0), ("Reach", 3), ("done", 0)]))
    rec.clock.now += 1
    rec.tick()
    assert rec.counts["empty"] == 1 and len(rec.finished) == 1
    assert len([p for p in rec.out.iterdir() if p.is_dir()]) == 1
    assert CELL_STATES[0] in rec.finished[0].states


def test_a_label_may_name_the_trial_it_is_for(tmp_path):
    rec, _ = _recorder(tmp_path)
    _feed(rec, _stream([("Reach", 10), ("done", 0), ("Reach", 10), ("done", 0),
                        ("Reach", 5)]))
    rec.clock.now += 0.5
    rec.tick()
    first, second = (r.row for r in rec.finished)
    assert rec.label(f"failure:jammed @ {first}").row == first  # not the last that ended
    assert rec.label("success").row == second  # the last one still takes its own
    with pytest.raises(LabelRejectedError, match=f"{first} is labelled 'failure:jammed'") as e:
        rec.label(f"success@{first}")
    assert e.value.reason == "twice"
    running = rec.bag.path.name
    with pytest.raises(LabelRejectedError, match=f"{running} is running") as e:
        rec.label(f"success@{running}")
    assert e.value.reason == "no-row"
    for bad in ("success@", "failure:a@", "@" + first):
        with pytest.raises(LabelRejectedError) as e:
            rec.label(bad)
        assert e.value.reason == "malformed"
    rows = {r[0]: r for r in _rows(rec)[1:]}
    assert rows[first][1:3] == ["failure", "jammed"] and rows[second][1:3] == ["success", ""]
