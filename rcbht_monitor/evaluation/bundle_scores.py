"""Scores of a trained model bundle on labelled trials (``rcbht evaluate --model``): per
checkpoint, and per trial as a latched alarm (any failure verdict, or the anytime alarm)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any

from rcbht_monitor.features.labels import label_of

if TYPE_CHECKING:
    from rcbht_monitor.features.checkpoints import EncodedTrial
    from rcbht_monitor.learn.bundle import ModelBundle

Verdicts = list[dict[str, Any]]
COLUMNS = ("n", "success", "failure", "accuracy", "balanced_accuracy", "success_recall",
           "failure_recall")


def bundle_verdicts(bundle: ModelBundle, encoded: Iterable[EncodedTrial]
                    ) -> list[tuple[int, Verdicts]]:
    """``(label, verdicts)`` per trial: its label (1 = failure) and ``bundle.predict_trial``.

    Raises:
        ValueError: a trial has no known outcome.
    """
    return [(label_of(et.trial), bundle.predict_trial(et)) for et in encoded]


def _share(hits: float, n: int) -> float | None:
    return round(hits / n, 6) if n else None


def binary_scores(pairs: Sequence[tuple[int, int]]) -> dict[str, Any]:
    """Scores of ``(label, predicted)`` pairs (1 = failure): counts, accuracy, each class's
    recall (None without trials of the class) and balanced accuracy (mean of the recalls
    there are)."""
    n = len(pairs)
    fail = sum(y for y, _ in pairs)
    counts = {"success_recall": n - fail, "failure_recall": fail}
    recall = {name: sum(y == p == cls for y, p in pairs) / count
              for cls, (name, count) in enumerate(counts.items()) if count}
    return {"n": n, "success": n - fail, "failure": fail,
            "accuracy": _share(sum(y == p for y, p in pairs), n),
            "balanced_accuracy": _share(sum(recall.values()), len(recall)),
            **{name: _share(recall[name], 1) if name in recall else None for name in counts}}


def checkpoint_scores(rows: Sequence[tuple[int, Verdicts]], order: Sequence[str] = ()
                      ) -> dict[str, dict[str, Any]]:
    """Per checkpoint reached (in ``order``, the task's; others after them): the trial count
    ``n``, successes and failures among them, accuracy, balanced accuracy and each class's
    recall (None: no such trials)."""
    pairs: dict[str, list[tuple[int, int]]] = {}
    for label, verdicts in rows:
        for v in verdicts:
            if v["checkpoint"] != "alarm":
                pairs.setdefault(v["checkpoint"], []).append(
                    (label, int(v["verdict"] == "failure")))
    ranked = sorted(pairs, key=lambda c: list(order).index(c) if c in order else len(order))
    return {name: binary_scores(pairs[name]) for name in ranked}


def latched_alarms(rows: Sequence[tuple[int, Verdicts]]) -> dict[str, dict[str, Any]]:
    """Per class, how many trials raised the monitor's latched alarm: a confident failure
    (``outcome`` failure; uncertain does not latch) at any checkpoint or the anytime alarm
    (``alarmed``, ``rate``), and the anytime alarm alone (``anytime``)."""
    out = {}
    for label, name in ((0, "success"), (1, "failure")):
        mine = [verdicts for y, verdicts in rows if y == label]
        alarmed = sum(any(v.get("outcome", v["verdict"]) == "failure" for v in vs)
                      for vs in mine)
        anytime = sum(any(v["checkpoint"] == "alarm" for v in vs) for vs in mine)
        out[name] = {"n": len(mine), "alarmed": alarmed, "anytime": anytime,
                     "rate": _share(alarmed, len(mine))}
    return out


def score_bundle(bundle: ModelBundle, encoded: Iterable[EncodedTrial],
                 progress: Callable[[Iterable], Iterable] = iter) -> dict[str, Any]:
    """Score ``bundle`` on ``encoded`` trials: ``{"checkpoints": ..., "trials": ...}`` as
    :func:`checkpoint_scores` and :func:`latched_alarms` give them.

    Raises:
        ValueError: a trial has no known outcome.
    """
    rows = bundle_verdicts(bundle, progress(encoded))
    return {"checkpoints": checkpoint_scores(rows, bundle.config.task.checkpoints),
            "trials": latched_alarms(rows)}


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    return f"{100 * v:.1f}" if isinstance(v, float) else str(v)


def format_scores(scores: dict[str, Any]) -> str:
    """The scores as a plain-text table (percentages) and the latched-alarm lines."""
    head = ("checkpoint", "n", "succ.", "fail.", "acc.%", "bal.acc.%", "succ.rec.%",
            "fail.rec.%")
    lines = ["".join(f"{h:>11}" if k else f"{h:<11}" for k, h in enumerate(head))]
    for name, m in scores["checkpoints"].items():
        lines.append(f"{name:<11}" + "".join(f"{_cell(m[c]):>11}" for c in COLUMNS))
    lines.append("latched alarm per trial (a failure verdict at any checkpoint, or the "
                 "anytime alarm):")
    for name, t in scores["trials"].items():
        rate = "-" if t["rate"] is None else f"{100 * t['rate']:.1f} %"
        lines.append(f"  {name} trials alarmed: {t['alarmed']} of {t['n']} ({rate}); "
                     f"by the anytime alarm: {t['anytime']}")
    return "\n".join(lines)
