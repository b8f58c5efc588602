"""What a trial is labelled with: its outcome as a class, and its recording domain."""

from __future__ import annotations

from rcbht_monitor.io.trials import Trial

DOMAINS = ("SIM", "REAL")


def label_of(trial: Trial) -> int:
    """1 for a failure, 0 for a success.

    Raises:
        ValueError: the trial's outcome is unknown.
    """
    if trial.outcome not in ("success", "failure"):
        raise ValueError(f"{trial.id}: unknown outcome; name the dataset *_SUCCESS*/*_ERROR* or "
                         "pass --outcome")
    return int(trial.outcome == "failure")


def domain_of(dataset: str) -> str:
    """``SIM`` or ``REAL`` from the dataset name's prefix (anything else: ``ALL``)."""
    head = dataset.split("_", 1)[0].upper()
    return head if head in DOMAINS else "ALL"
