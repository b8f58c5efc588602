"""Shift protocols: leave one recording session out, and the deviation boundary.

**Sessions** (:func:`~rcbht_monitor.features.labels.sessions`, shared with the success-only
calibration): a trial name starting ``YYYYMMDD-HHMM`` (the SIM
successes) or ``YYYYMMDD`` (the REAL trials) was recorded then; trials of one domain whose
recording times are less than :data:`SESSION_GAP_H` hours apart (sorted, each to the
previous) form one session, so an evening that runs past midnight stays one session and a
date alone is one. A bag's trial without a date (``<bag>#<n>``) belongs to its bag's
session (a bag of back-to-back trials is one recording session). Trials without a date
otherwise (the SIM failures, ``XX...``) belong to no session:
:func:`session_splits` spreads them over the folds (stratified by failure class, shuffled
per repeat), so every fold holds a left-out session plus failures; a fold whose training
part lacks a class is left out and reported.

**Boundary** (:func:`deviation_magnitude`): a SIM failure's goal-pose offset from its name,
as the largest of ``|x| / 10 mm``, ``|y| / 10 mm`` and ``|r| / 0.5 rad`` (about the largest
|y| and |r| among the dev failures), binned by :data:`MAGNITUDE_BINS`; the smaller the
magnitude, the closer the trial is to a success. ``XX`` alone (no offset recorded) and
unnamed failures have no magnitude.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import partial
from typing import Any

import numpy as np

from rcbht_monitor.evaluation.operator import (
    ALARMS,
    Splits,
    TrialRecord,
    summarise_records,
)
from rcbht_monitor.features.labels import SESSION_GAP_H, recorded_at, sessions
from rcbht_monitor.io.trials import parse_deviation

__all__ = ["SESSION_GAP_H", "recorded_at", "sessions"]  # their home: features/labels.py

SCALES = {"x": 0.010, "y": 0.010, "r": 0.5}
MAGNITUDE_BINS = (0.0, 0.25, 0.5, 0.75, 1.0, np.inf)
CALIBRATION_BINS = 10


def session_splits(session: Sequence[str | None], labels: np.ndarray, strata: Sequence[str],
                   seed: int) -> tuple[Splits, list[str], list[str]]:
    """Leave-one-session-out splits.

    Args:
        session: each trial's recording session (None: undated).
        labels: each trial's label (1 = failure).
        strata: each trial's stratum: the undated trials are dealt round the folds by it.
        seed: shuffles that dealing.

    Returns:
        ``(splits, the session of each split, the sessions left out because their training
        or test trials would lack a class)``.
    """
    names = sorted({s for s in session if s is not None})
    rng = np.random.default_rng(seed)
    free = [i for i, s in enumerate(session) if s is None]
    deal = {}
    for st in sorted(set(strata[i] for i in free)):
        mine = rng.permutation([i for i in free if strata[i] == st])
        offset = int(rng.integers(len(names))) if names else 0
        for k, i in enumerate(mine):
            deal[int(i)] = (k + offset) % max(len(names), 1)
    splits, kept, dropped = [], [], []
    for f, name in enumerate(names):
        test = np.array([i for i, s in enumerate(session) if s == name or
                         (s is None and deal[i] == f)], int)
        train = np.setdiff1d(np.arange(len(session)), test)
        if len(np.unique(labels[train])) < 2 or len(np.unique(labels[test])) < 2:
            dropped.append(name)
            continue
        splits.append((train, test))
        kept.append(name)
    return splits, kept, dropped


def deviation_magnitude(name: str) -> float | None:
    """The normalised goal-pose offset of a SIM failure name (module doc), or None."""
    dev = parse_deviation(name)
    if dev is None:
        return None
    parts = [abs(v) / SCALES[a] for a in SCALES if (v := getattr(dev, a)) is not None]
    return max(parts) if parts else None


def magnitude_bin(m: float | None, edges: Sequence[float] = MAGNITUDE_BINS) -> str:
    """The bin label of a magnitude (``[lo, hi)``), or ``no offset`` for None."""
    if m is None:
        return "no offset"
    for lo, hi in zip(edges[:-1], edges[1:]):
        if lo <= m < hi:
            return f"{lo:g}-{hi:g}" if np.isfinite(hi) else f">= {lo:g}"
    return f">= {edges[-1]:g}"


def boundary_bins(records: Sequence[TrialRecord]) -> dict[str, dict[str, Any]]:
    """Per magnitude bin of the failures (smallest first): distinct trials, records (a
    trial once per repeat), the latched figures (:func:`summarise_records`) and the shares
    of checkpoint verdicts that are confident failures and uncertain."""
    groups: dict[str, list[TrialRecord]] = {}
    for r in records:
        if r.label == 1:
            name = r.trial.rsplit("/", 1)[-1]
            groups.setdefault(magnitude_bin(deviation_magnitude(name)), []).append(r)
    order = [magnitude_bin(lo) for lo in MAGNITUDE_BINS[:-1]] + ["no offset"]
    out = {}
    for b in [b for b in order if b in groups]:
        s = summarise_records(groups[b])
        cps = [d for r in groups[b] for d in r.decisions if d.checkpoint not in ALARMS]
        p = np.array([d.p_failure for d in cps])
        out[b] = {"trials": len({r.trial for r in groups[b]}), "records": len(groups[b]),
                  "alarmed_share": s["alarmed_share"],
                  "fraction_median": s["fraction_median"],
                  "delay_contact_median": s["delay_contact_median"],
                  "verdicts": len(cps),
                  "confident_failure_share": float(np.mean([d.alarms() for d in cps])),
                  "uncertain_share": s["uncertain_share"],
                  "p_failure_median": float(np.median(p)),
                  "p_failure_below_0_9": float(np.mean(p < 0.9))}
    return out


def calibration(records: Sequence[TrialRecord], bins: int = CALIBRATION_BINS
                ) -> dict[str, list[dict[str, Any]]]:
    """Reliability curve of out-of-fold ``p_failure`` per checkpoint: per equal-width bin
    of p, the verdicts in it, their mean p and the share that are failures."""
    by_cp: dict[str, list[tuple[float, int]]] = {}
    for r in records:
        for d in r.decisions:
            if d.checkpoint not in ALARMS:
                by_cp.setdefault(d.checkpoint, []).append((d.p_failure, r.label))
    out = {}
    for cp, rows in by_cp.items():
        p = np.array([x for x, _ in rows])
        y = np.array([v for _, v in rows])
        idx = np.minimum((p * bins).astype(int), bins - 1)
        out[cp] = [{"lo": k / bins, "hi": (k + 1) / bins, "n": int((idx == k).sum()),
                    "mean_p": float(p[idx == k].mean()),
                    "failure_share": float(y[idx == k].mean())}
                   for k in range(bins) if (idx == k).any()]
    return out


def per_session(records: Sequence[TrialRecord], session_of: Mapping[str, str | None]
                ) -> dict[str, dict[str, Any]]:
    """False alarms on each left-out session's successes (summed over repeats)."""
    out: dict[str, dict[str, Any]] = {}
    for r in records:
        s = session_of.get(r.trial)
        if s is None or r.label != 0:
            continue
        row = out.setdefault(s, {"successes": 0, "false_alarms": 0})
        row["successes"] += 1
        row["false_alarms"] += int(r.outcome()["alarm"])
    return dict(sorted(out.items()))


def _session_folds(seed: int, session: Sequence[str | None], labels: np.ndarray,
                   strata: Sequence[str]) -> Splits:
    return session_splits(session, labels, strata, seed)[0]


def session_protocol(encoded: Sequence[Any], tables: Mapping[str, Any] | None, cfg: Any,
                     repeats: int = 10, seed: int = 0, search: bool = True,
                     progress: Any = lambda it, **kw: it) -> dict[str, Any]:
    """Leave one recording session out, per domain (module doc): the latched figures on
    the left-out sessions' trials, per repeat of the dealing of the undated trials.

    Args:
        encoded, tables, cfg, search: as :func:`~rcbht_monitor.evaluation.operator.run_splits`.
        repeats, seed, progress: as :func:`~rcbht_monitor.evaluation.operator.repeated`.
    """
    from rcbht_monitor.evaluation.operator import by_domain, repeated
    from rcbht_monitor.features.labels import failure_class_of, label_of

    out: dict[str, Any] = {"protocol": "leave one session out", "gap_h": SESSION_GAP_H,
                           "domains": {}}
    for dom, items in by_domain(encoded).items():
        sess = sessions([e.trial.name for e in items], [dom] * len(items))
        y = np.array([label_of(e.trial) for e in items])
        strata = [failure_class_of(e.trial) or str(label_of(e.trial)) for e in items]
        splits0, kept, dropped = session_splits(sess, y, strata, seed)
        info = {"sessions": {s: {"trials": sum(x == s for x in sess),
                                 "successes": int(sum(x == s and v == 0
                                                      for x, v in zip(sess, y))),
                                 "failures": int(sum(x == s and v == 1
                                                     for x, v in zip(sess, y)))}
                             for s in sorted({x for x in sess if x})},
                "undated": sum(x is None for x in sess), "left_out": kept,
                "not_testable": dropped}
        if not splits0:
            out["domains"][dom] = {**info, "skipped": "no session can be left out with both "
                                   "classes in training and in the left-out fold"}
            continue
        make = partial(_session_folds, session=sess, labels=y, strata=strata)
        res = repeated(make, items, tables, cfg, repeats, seed, search, progress,
                       f"session {dom}")
        of = {e.trial.id: s for e, s in zip(items, sess)}
        recs = [TrialRecord.from_dict(r) for rr in res["records"] for r in rr]
        out["domains"][dom] = {**info, **res, "per_session": per_session(recs, of)}
    return out


def boundary_protocol(operator: Mapping[str, Any]) -> dict[str, Any]:
    """Per domain, from the stratified-CV records of :func:`~.operator.operator_cv` (every
    repeat pooled): the failures' figures per deviation-magnitude bin and the calibration
    of ``p_failure`` per checkpoint."""
    out: dict[str, Any] = {"protocol": "boundary", "scales": SCALES,
                           "bins": [b for b in MAGNITUDE_BINS if np.isfinite(b)],
                           "domains": {}}
    for dom, res in operator["domains"].items():
        if "records" not in res:
            continue
        recs = [TrialRecord.from_dict(r) for rr in res["records"] for r in rr]
        out["domains"][dom] = {"repeats": len(res["records"]),
                               "magnitude": boundary_bins(recs),
                               "calibration": calibration(recs)}
    return out
