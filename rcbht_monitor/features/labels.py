"""What a trial is labelled with: its outcome as a class, its failure class, and its
recording domain."""

from __future__ import annotations

from rcbht_monitor.io.trials import Trial, named_failure_class

DOMAINS = ("SIM", "REAL")


def label_of(trial: Trial) -> int:
    """1 for a failure, 0 for a success.

    Raises:
        ValueError: the trial's outcome is unknown.
    """
    if trial.outcome not in ("success", "failure"):
        raise ValueError(f"{trial.id}: unknown outcome; name the dataset *_SUCCESS*/*_ERROR*, "
                         "pass --outcome, or give it in a labels file (--labels)")
    return int(trial.outcome == "failure")


def failure_class_of(trial: Trial) -> str | None:
    """The class the failure-pattern model learns for a failure: the labels file's
    ``failure_class``, else the one its HIRO name gives; None for a success or a failure of
    no known class."""
    if trial.outcome != "failure":
        return None
    return trial.failure_class or named_failure_class(trial.name)


def domain_of(dataset: str) -> str:
    """``SIM`` or ``REAL`` from the dataset name's prefix (anything else: ``ALL``)."""
    head = dataset.split("_", 1)[0].upper()
    return head if head in DOMAINS else "ALL"
