"""What a trial is labelled with: its outcome as a class, its failure class, and its
recording domain."""

from __future__ import annotations

import re
from collections.abc import Sequence
from datetime import datetime

from rcbht_monitor.io.trials import Trial, named_failure_class

DOMAINS = ("SIM", "REAL")
SESSION_GAP_H = 6.0
_STAMP = re.compile(r"^(\d{8})(?:-(\d{4}))?(?!\d)")
_BAG_TRIAL = re.compile(r"^(.+)#\d+$")  # the n-th trial of a bag: <bag>#<n>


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


def recorded_at(name: str) -> datetime | None:
    """The recording time a trial name starts with (``YYYYMMDD[-HHMM]``), or None."""
    m = _STAMP.match(name)
    if not m:
        return None
    try:
        return datetime.strptime(m.group(1) + (m.group(2) or "0000"), "%Y%m%d%H%M")
    except ValueError:
        return None


def sessions(names: Sequence[str], domains: Sequence[str],
             gap_h: float = SESSION_GAP_H) -> list[str | None]:
    """Each trial's recording session: the dated trials of a domain, in time order, each
    within ``gap_h`` of the one before it.

    Args:
        names: the trials' names (the date and time in them).
        domains: their domains.
        gap_h: hours; a trial later than this after the one before it starts a new session.

    Returns:
        Per trial, ``DOMAIN:`` and the stamp of the session's first trial (e.g.
        ``SIM:20160729-2221``; an undated bag trial's: ``DOMAIN:<bag>``), or None for
        another name without a date.
    """
    stamps = [recorded_at(n) for n in names]
    out: list[str | None] = [None] * len(names)
    for dom in sorted(set(domains)):
        idx = sorted((i for i, d in enumerate(domains) if d == dom and stamps[i]),
                     key=lambda i: stamps[i])  # type: ignore[arg-type, return-value]
        label, last = None, None
        for i in idx:
            t = stamps[i]
            assert t is not None
            if last is None or (t - last).total_seconds() > 3600 * gap_h:
                stamp = _STAMP.match(names[i])
                label = f"{dom}:{stamp.group(0) if stamp else t}"
            out[i], last = label, t
    for i, name in enumerate(names):
        bag = _BAG_TRIAL.match(name)
        if out[i] is None and bag:
            out[i] = f"{domains[i]}:{bag.group(1)}"
    return out
