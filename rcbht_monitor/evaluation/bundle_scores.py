"""Scores of a trained model bundle on labelled trials (``rcbht evaluate --model``): per
checkpoint, and per trial as a latched alarm (any failure verdict, or the anytime alarm)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any

from rcbht_monitor.evaluation.formatting import NEVER, number, percent, share
from rcbht_monitor.evaluation.operator import ALARM, Decision, TrialRecord, summarise_records
from rcbht_monitor.features.labels import label_of

if TYPE_CHECKING:
    from rcbht_monitor.features.checkpoints import EncodedTrial
    from rcbht_monitor.learn.bundle import ModelBundle
    from rcbht_monitor.taxonomy.config import TaxonomyConfig

Verdicts = list[dict[str, Any]]
SHARE_DIGITS = 6  # the shares in metrics.json, rounded
COLUMNS = ("n", "success", "failure", "accuracy", "balanced_accuracy", "success_recall",
           "failure_recall")


def bundle_verdicts(bundle: ModelBundle, encoded: Iterable[EncodedTrial]
                    ) -> list[tuple[int, Verdicts]]:
    """``(label, verdicts)`` per trial: its label (1 = failure) and ``bundle.predict_trial``.

    Raises:
        ValueError: a trial has no known outcome.
    """
    return [(label_of(et.trial), bundle.predict_trial(et)) for et in encoded]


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
            "accuracy": share(sum(y == p for y, p in pairs), n, SHARE_DIGITS),
            "balanced_accuracy": share(sum(recall.values()), len(recall), SHARE_DIGITS),
            **{name: round(recall[name], SHARE_DIGITS) if name in recall else None
               for name in counts}}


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
        alarmed = sum(any(Decision.from_verdict(v, 0.0).alarms() for v in vs) for vs in mine)
        anytime = sum(any(v["checkpoint"] == "alarm" for v in vs) for vs in mine)
        out[name] = {"n": len(mine), "alarmed": alarmed, "anytime": anytime,
                     "rate": share(alarmed, len(mine), SHARE_DIGITS)}
    return out


def trial_record(et: EncodedTrial, label: int, verdicts: Verdicts,
                 cfg: TaxonomyConfig | None = None) -> TrialRecord:
    """A trial's verdicts as an operator-level record: each checkpoint verdict at its last
    sample, the alarm at its ``t`` (s from the first sample), first contact as the monitor
    finds it.

    Args:
        et: the encoded trial.
        label: its label (1 = failure).
        verdicts: its verdicts (:func:`bundle_verdicts`).
        cfg: the taxonomy whose task finds the contact (None: the default task's).
    """
    from rcbht_monitor.features.labels import domain_of
    from rcbht_monitor.features.prefix import trial_contact
    from rcbht_monitor.taxonomy.config import load_config

    t0 = float(et.trial.t[0])
    dec = [Decision.from_verdict(v, v["t"] if v["checkpoint"] == ALARM else
                                 float(et.trial.t[et.checkpoints[v["checkpoint"]].n_samples
                                                  - 1]) - t0) for v in verdicts]
    contact = trial_contact(et.trial, cfg or load_config())
    return TrialRecord(et.trial.id, domain_of(et.trial.dataset), label,
                       float(et.trial.t_end) - t0, None if contact is None else contact - t0,
                       dec)


def score_bundle(bundle: ModelBundle, encoded: Iterable[EncodedTrial],
                 progress: Callable[[Iterable], Iterable] = iter) -> dict[str, Any]:
    """Score a bundle on labelled trials.

    Args:
        bundle: the model bundle.
        encoded: the trials, encoded with the bundle's taxonomy.
        progress: wraps the trials for a progress bar (``tqdm``-like).

    Returns:
        ``{"checkpoints": ..., "trials": ..., "operator": ...}`` as
        :func:`checkpoint_scores`, :func:`latched_alarms` and
        :func:`~rcbht_monitor.evaluation.operator.summarise_records` give them.

    Raises:
        ValueError: a trial has no known outcome.
    """
    encoded = list(encoded)
    rows = bundle_verdicts(bundle, progress(encoded))
    records = [trial_record(et, y, vs, bundle.config) for et, (y, vs) in zip(encoded, rows)]
    return {"checkpoints": checkpoint_scores(rows, bundle.config.task.checkpoints),
            "trials": latched_alarms(rows), "operator": summarise_records(records)}


def _cell(v: Any) -> str:
    return percent(v, "-", sign="") if v is None or isinstance(v, float) else str(v)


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
        lines.append(f"  {name} trials alarmed: {t['alarmed']} of {t['n']} "
                     f"({percent(t['rate'], '-')}); "
                     f"by the anytime alarm: {t['anytime']}")
    op = scores.get("operator")
    if op and op["failures"]:
        half, med = op["by_fraction"]["0.5"], op["delay_contact_median"]
        lines.append(f"  failures alarmed by half the trial: {percent(half)}; median delay "
                     "after first contact: " + number(med, " s", NEVER)
                     + f" (over the {op['failures_with_contact']} with a contact)")
    return "\n".join(lines)
