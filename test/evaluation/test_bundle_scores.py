"""Scores of a given bundle's verdicts: per checkpoint and the per-trial latched alarm."""

from __future__ import annotations

from rcbht_monitor.evaluation.bundle_scores import (
    binary_scores,
    checkpoint_scores,
    format_scores,
    latched_alarms,
)


def _v(checkpoint: str, verdict: str) -> dict:
    return {"trial": "D/T", "checkpoint": checkpoint, "verdict": verdict, "p_failure": 0.5,
            "failure_class": None}


def test_scores_per_checkpoint_and_latched_alarm():
    rows = [(0, [_v("approach", "success"), _v("end", "success")]),
            (0, [_v("approach", "failure"), _v("end", "success")]),
            (0, [_v("approach", "success"), _v("alarm", "failure"), _v("end", "success")]),
            (1, [_v("approach", "success"), _v("rotation", "failure"), _v("end", "failure")])]
    cps = checkpoint_scores(rows, ("approach", "rotation", "insertion", "mating", "end"))
    assert list(cps) == ["approach", "rotation", "end"]
    assert cps["approach"] == {"n": 4, "success": 3, "failure": 1, "accuracy": 0.5,
                               "balanced_accuracy": round(2 / 6, 6),
                               "success_recall": round(2 / 3, 6), "failure_recall": 0.0}
    assert cps["rotation"]["success_recall"] is None
    assert cps["rotation"]["balanced_accuracy"] == cps["rotation"]["failure_recall"] == 1.0
    assert cps["end"]["accuracy"] == 1.0
    alarms = latched_alarms(rows)
    assert alarms["success"] == {"n": 3, "alarmed": 2, "anytime": 1, "rate": round(2 / 3, 6)}
    assert alarms["failure"] == {"n": 1, "alarmed": 1, "anytime": 0, "rate": 1.0}
    text = format_scores({"checkpoints": cps, "trials": alarms})
    assert "success trials alarmed: 2 of 3 (66.7 %)" in text
    assert text.splitlines()[2].split() == ["rotation", "1", "0", "1", "100.0", "100.0", "-",
                                            "100.0"]


def test_binary_scores_of_one_class_and_of_none():
    assert binary_scores([(1, 1), (1, 0)]) == {
        "n": 2, "success": 0, "failure": 2, "accuracy": 0.5, "balanced_accuracy": 0.5,
        "success_recall": None, "failure_recall": 0.5}
    assert binary_scores([])["accuracy"] is None
