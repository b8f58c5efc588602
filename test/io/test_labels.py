"""Labels files and input discovery: rows, #n selection, what is labelled, and every error."""

from __future__ import annotations

import pytest

from rcbht_monitor.io.labels import LabelError, read_labels, write_labels
from rcbht_monitor.io.sources import find_inputs, template_rows
from rcbht_monitor.io.synthetic import synthetic_trial, write_trial

from helpers.bags import cell_bag, cell_task, synthetic_trials


@pytest.fixture
def inputs(tmp_path):
    """A HIRO-style dataset of two trials and a folder holding a bag of three trials."""
    for k in range(2):
        write_trial(synthetic_trial("success", seed=k, duration=2.0),
                    tmp_path / "data" / "SYN_SUCCESS" / f"T{k}")
    cell_bag(tmp_path / "data" / "bags" / "run1", synthetic_trials())
    return tmp_path / "data", cell_task(tmp_path)


def _csv(path, text: str):
    path.write_text(text)
    return read_labels(path)


def test_without_labels_every_trial_is_found_bags_expanded(inputs):
    root, task = inputs
    refs = find_inputs([root], task)
    assert [r.label(root) for r in refs] == ["SYN_SUCCESS/T0", "SYN_SUCCESS/T1", "bags/run1#1",
                                             "bags/run1#2", "bags/run1#3"]
    assert [r.load(task).outcome for r in refs] == ["success", "success", None, None, None]
    assert template_rows(refs, root)[1:3] == [("SYN_SUCCESS/T1", "success", None),
                                              ("bags/run1#1", None, None)]
    # the bag's file, and the bag folder, are the same trials
    assert [r.key for r in find_inputs([root / "bags" / "run1" / "run1_0.mcap"], task)] == \
        [r.key for r in refs[2:]]


def test_labels_select_and_label_the_trials(inputs):
    root, task = inputs
    labels = _csv(root / "LABELS.csv", "trial,outcome,failure_class\n"
                  "bags/run1#2,failure,early-contact\nbags/run1#1,Success,\n\n"
                  "SYN_SUCCESS,failure,\n")
    refs = find_inputs([], task, labels)
    assert [r.label(root) for r in refs] == ["bags/run1#2", "bags/run1#1", "SYN_SUCCESS/T0",
                                             "SYN_SUCCESS/T1"]
    loaded = [r.load(task) for r in refs]
    assert [(t.outcome, t.failure_class) for t in loaded] == [
        ("failure", "early-contact"), ("success", None), ("failure", None), ("failure", None)]
    assert loaded[0].name == "run1#2" and loaded[0].state_names == ("Reach",)
    # paths and labels: every trial found must be labelled
    assert len(find_inputs([root / "SYN_SUCCESS"], task, labels)) == 2
    with pytest.raises(LabelError, match=r"1 trial\(s\) found but not labelled in .*LABELS.csv, "
                       r"e.g. bags/run1#3; add a row for each:\n  bags/run1#3,success\|failure"
                       r"\n\(rcbht labels PATHS -o NEW.csv"):
        find_inputs([root], task, labels)
    # a whole bag; an empty outcome is fine to predict, not to train
    labels = _csv(root / "L2.csv", "trial,outcome\nbags/run1,\n")
    assert len(find_inputs([], task, labels)) == 3
    with pytest.raises(LabelError, match=r"L2.csv line 2 \(bags/run1\): no outcome; write "
                       "success or failure"):
        find_inputs([], task, labels, require_outcome=True)


def test_a_note_column_is_read_past(inputs):
    root, task = inputs
    labels = _csv(root / "LABELS.csv", "trial,outcome,failure_class,note\n"
                  "bags/run1#1,failure,jammed,\"ended by the idle timeout, 1 s\"\n"
                  "bags/run1#2,,,incomplete: recorder stopped\n")
    assert [(r.outcome, r.failure_class) for r in labels.rows] == [("failure", "jammed"),
                                                                  (None, None)]
    assert len(find_inputs([], task, labels)) == 2


@pytest.mark.parametrize("text, match", [
    ("trial,result\nx,success\n", r"line 1: the header is trial,outcome, "
                                  r"trial,outcome,failure_class or "
                                  r"trial,outcome,failure_class,note, got trial,result"),
    ("trial,outcome\nSYN_SUCCESS/T0,succeeded\n", r"line 2 \(SYN_SUCCESS/T0\): outcome "
                                                  r"'succeeded' is not one of success, failure"),
    ("trial,outcome\nbags/run1#1,success\n\nbags/run1#1,failure\n",
     r"line 4 \(bags/run1#1\): a duplicate of line 2"),
    ("trial,outcome\nbags/run1#0,success\n", r"line 2 \(bags/run1#0\): trials of a bag count "
                                             "from #1"),
    ("trial,outcome,failure_class\nSYN_SUCCESS/T0,success,+x\n",
     r"line 2 \(SYN_SUCCESS/T0\): a failure_class \('\+x'\) is for failures only"),
    ("trial,outcome\nSYN_SUCCESS/T0,success,extra\n", r"line 2: expected trial,outcome, got"),
])
def test_malformed_labels_name_the_line(inputs, text, match):
    with pytest.raises(LabelError, match=match):
        _csv(inputs[0] / "LABELS.csv", text)


@pytest.mark.parametrize("row, match", [
    ("bags/run2,success", r"line 2 \(bags/run2\): no such trial \(.*bags/run2 does not exist"),
    ("bags/run1#4,success", r"line 2 \(bags/run1#4\): the bag has 3 trial\(s\), no #4"),
    ("SYN_SUCCESS/T0#1,success", r"line 2 \(SYN_SUCCESS/T0#1\): #1 selects a trial of a bag"),
    ("bags,success\nbags/run1#2,failure", r"line 3 \(bags/run1#2\): bags/run1#2 is labelled "
                                          "by line 2 too"),
])
def test_label_rows_naming_no_trial_or_one_twice(inputs, row, match):
    root, task = inputs
    labels = _csv(root / "LABELS.csv", f"trial,outcome\n{row}\n")
    with pytest.raises(LabelError, match=match):
        find_inputs([], task, labels)


def test_write_labels_never_overwrites(tmp_path):
    out = write_labels(tmp_path / "L.csv", [("a#1", None, None), ("b", "failure", "+x")])
    assert out.read_text() == "trial,outcome,failure_class\na#1,,\nb,failure,+x\n"
    with pytest.raises(FileExistsError, match="L.csv exists"):
        write_labels(out, [])
    with pytest.raises(FileNotFoundError, match="no such labels file"):
        read_labels(tmp_path / "none.csv")
