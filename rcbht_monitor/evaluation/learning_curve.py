"""The learning curve of a new team: trial-level figures of bundles trained on few labels,
held out by recording session.

A *fold* holds out one recording session's successes (:func:`success_folds`: sessions of at
least ``min_test`` successes). In each fold and seed, ``n_success`` successes are drawn from
the other sessions of the same domain (at most as many as there are: the cell reports the
count it got) and ``n_failure`` failures from the failures outside the held-out session; a
bundle is trained on them exactly as ``rcbht train`` does (:func:`~rcbht_monitor.learn.
training.train_bundle`: no failure gives a success-only bundle), without its anytime and
failure-pattern models (the learning curve is that of the checkpoint verdicts), and decides
on the held-out session's successes and every failure it did not train on. The trial's
latched alarm and the figures are those of :mod:`~rcbht_monitor.evaluation.operator`: false
alarms on the held-out successes, failures alarmed, the uncertain share of the checkpoint
verdicts, and when the alarm rises (median message time from the trial's first sample, and
median fraction of the trial, over the failures it alarms); *flagged*: trials whose alarm
rose or that had an uncertain (WARN) verdict, among failures and held-out successes.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from rcbht_monitor.evaluation.formatting import number, percent
from rcbht_monitor.evaluation.operator import Decision, TrialRecord, summarise_records
from rcbht_monitor.features.checkpoints import EncodedTrial
from rcbht_monitor.features.labels import domain_of, label_of, sessions
from rcbht_monitor.learn.bundle import ModelBundle
from rcbht_monitor.taxonomy.config import TaxonomyConfig

SUCCESSES = (5, 10, 20, None)  # None: all the fold offers
FAILURES = (0, 2, 5, 10, 20)
EXTRA_CELLS = ((4, 16),)  # (successes, failures) outside the grid: a first week's 20 labels
TARGETS = {"success_only": {"successes": 20, "failures": 0, "alarmed_share": 0.90,
                            "false_alarm_rate": 0.02},
           "first_week": {"successes": 4, "failures": 16, "alarmed_share": 0.95,
                          "false_alarm_rate": 0.02, "uncertain_share": 0.15}}


def session_labels(encoded: Sequence[EncodedTrial]) -> list[str | None]:
    """Each trial's recording session (:func:`~rcbht_monitor.features.labels.sessions`),
    else its bag (``<bag>#<n>``), else None."""
    out = sessions([e.trial.name for e in encoded],
                   [domain_of(e.trial.dataset) for e in encoded])
    for i, e in enumerate(encoded):
        if out[i] is None and "#" in e.trial.name:
            out[i] = f"{domain_of(e.trial.dataset)}:{e.trial.name.rpartition('#')[0]}"
    return out


def success_folds(encoded: Sequence[EncodedTrial], min_test: int = 5) -> list[str]:
    """The sessions whose successes are held out in turn: at least ``min_test`` of them."""
    counts: dict[str, int] = {}
    for e, s in zip(encoded, session_labels(encoded)):
        if s is not None and label_of(e.trial) == 0:
            counts[s] = counts.get(s, 0) + 1
    return sorted(s for s, n in counts.items() if n >= min_test)


def draw(encoded: Sequence[EncodedTrial], held: str, n_success: int | None, n_failure: int,
         seed: int, max_test_failures: int | None = None
         ) -> tuple[list[EncodedTrial], list[EncodedTrial]]:
    """``(train, test)`` of one cell (module docstring); ``max_test_failures``: at most that
    many of the failures not trained on are tested (drawn alike)."""
    rng = np.random.default_rng(seed)
    sess = session_labels(encoded)
    dom = held.split(":", 1)[0]
    mine = [i for i, e in enumerate(encoded) if domain_of(e.trial.dataset) == dom]
    succ = [i for i in mine if label_of(encoded[i].trial) == 0 and sess[i] != held]
    fail = [i for i in mine if label_of(encoded[i].trial) == 1 and sess[i] != held]
    succ = [int(i) for i in rng.permutation(succ)][:n_success]
    fail = [int(i) for i in rng.permutation(fail)]
    train_f, rest = fail[:n_failure], fail[n_failure:]
    test_s = [i for i in mine if sess[i] == held and label_of(encoded[i].trial) == 0]
    test_f = rest[:max_test_failures] + [i for i in mine if sess[i] == held and
                                         label_of(encoded[i].trial) == 1]
    return [encoded[i] for i in succ + train_f], [encoded[i] for i in test_s + test_f]


def records(bundle: ModelBundle, test: Iterable[EncodedTrial], fold: int = -1
            ) -> list[TrialRecord]:
    """Each test trial's checkpoint decisions by ``bundle`` (as the monitor gives them,
    at the time of each checkpoint's last sample)."""
    out = []
    for e in test:
        t0 = float(e.trial.t[0])
        dec = []
        for name, cp in e.checkpoints.items():
            v = bundle.predict_checkpoint(name, cp.encoding, e.pattern)
            dec.append(Decision(name, float(e.trial.t[cp.n_samples - 1]) - t0, v["verdict"],
                                float(v["p_failure"]), v["outcome"], v["novelty"]))
        out.append(TrialRecord(e.trial.id, domain_of(e.trial.dataset), label_of(e.trial),
                               float(e.trial.t_end - t0), None, dec, fold))
    return out


def _flagged(r: TrialRecord) -> bool:
    """Whether a trial's alarm rose or one of its verdicts was uncertain (WARN: "check
    this assembly")."""
    return r.outcome()["alarm"] or any(d.uncertain for d in r.decisions)


def cell_figures(recs: Sequence[TrialRecord]) -> dict[str, Any]:
    """The figures of one cell: :func:`summarise_records`', the median alarm time (s), and
    the trials flagged (:func:`_flagged`) among failures and successes."""
    s = summarise_records(recs)
    times = [o["alarm_t"] for r in recs if r.label == 1
             for o in [r.outcome()] if o["alarm"]]
    flagged = {y: [_flagged(r) for r in recs if r.label == y] for y in (0, 1)}
    return {k: s[k] for k in ("successes", "failures", "false_alarms", "false_alarm_rate",
                              "alarmed", "alarmed_share", "uncertain_share",
                              "fraction_median")} | \
        {"alarm_t_median": float(np.median(times)) if times else None,
         "failures_flagged": float(np.mean(flagged[1])) if flagged[1] else None,
         "successes_flagged": float(np.mean(flagged[0])) if flagged[0] else None}


def learning_curve(encoded: Sequence[EncodedTrial], cfg: TaxonomyConfig,
                   successes: Sequence[int | None] = SUCCESSES,
                   failures: Sequence[int] = FAILURES, seeds: Sequence[int] = range(5),
                   folds: Sequence[str] | None = None, search: bool = True,
                   max_test_failures: int | None = None,
                   train: Callable[..., ModelBundle] | None = None,
                   progress: Callable[[str], None] = lambda s: None,
                   target: float | None = None,
                   extra: Sequence[tuple[int | None, int]] = ()) -> dict[str, Any]:
    """Every cell of the grid (successes x failures, then the ``extra`` cells), pooled over
    folds and seeds: its figures (:func:`cell_figures`) and the training counts it got
    (mean, min); ``target``: the trial-level false-alarm rate the bundles are trained for
    (None: the default of each kind, as ``rcbht train``)."""
    from rcbht_monitor.learn.training import train_bundle

    train = train or train_bundle
    folds = list(folds) if folds is not None else success_folds(encoded)
    grid = [(n_s, n_f) for n_s in successes for n_f in failures]
    cells = {}
    for n_s, n_f in grid + [c for c in extra if c not in grid]:
        recs, counts = [], []
        for k, held in enumerate(folds):
            for seed in seeds:
                tr, te = draw(encoded, held, n_s, n_f, 1000 * k + seed, max_test_failures)
                labels = [label_of(e.trial) for e in tr]
                counts.append((labels.count(0), sum(labels)))
                bundle = train(tr, cfg, seed=seed, search=search, failure_classes=False,
                               anytime=False, target_false_alarm=target)
                recs += records(bundle, te, k)
        got = np.array(counts)
        key = f"{'all' if n_s is None else n_s}x{n_f}"
        cells[key] = {"successes_asked": n_s, "failures_asked": n_f,
                      "successes_mean": float(got[:, 0].mean()),
                      "successes_min": int(got[:, 0].min()),
                      "failures_mean": float(got[:, 1].mean()), **cell_figures(recs)}
        progress(f"{key}: " + format_cell(cells[key]))
    return {"folds": folds, "seeds": list(seeds), "cells": cells}


def target_sweep(encoded: Sequence[EncodedTrial], cfg: TaxonomyConfig,
                 targets: Sequence[float], successes: int | None = None,
                 seeds: Sequence[int] = range(5), folds: Sequence[str] | None = None,
                 progress: Callable[[str], None] = lambda s: None) -> dict[str, Any]:
    """Success-only bundles (``successes`` successes, no failure) trained for each
    trial-level false-alarm ``target`` (``rcbht train --target-false-alarm``): the
    trade-off between failures alarmed and false alarms on held-out sessions."""
    out = {}
    for t in targets:
        res = learning_curve(encoded, cfg, [successes], [0], seeds, folds, target=t)
        out[str(t)] = next(iter(res["cells"].values()))
        progress(f"target {t:g}: " + format_cell(out[str(t)]))
    return out


def sweep_table(sweep: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """A markdown table of a :func:`target_sweep`."""
    lines = ["| --target-false-alarm | failures alarmed | false alarms | uncertain | "
             "flagged: failures / successes |", "|---|---|---|---|---|"]
    for t, c in sweep.items():
        lines.append(f"| {t} | {_pct(c['alarmed_share'])} | {_pct(c['false_alarm_rate'])} | "
                     f"{_pct(c['uncertain_share'])} | {_pct(c['failures_flagged'])} / "
                     f"{_pct(c['successes_flagged'])} |")
    return lines


def _pct(x: float | None) -> str:
    return percent(x, "-")


def format_cell(c: Mapping[str, Any]) -> str:
    """One cell's figures in one line."""
    t = c["alarm_t_median"]
    return (f"{c['successes_mean']:.1f} successes, {c['failures_mean']:.1f} failures: "
            f"alarmed {_pct(c['alarmed_share'])} of {c['failures']}, false alarms "
            f"{_pct(c['false_alarm_rate'])} of {c['successes']}, uncertain "
            f"{_pct(c['uncertain_share'])}, failures flagged {_pct(c['failures_flagged'])}, "
            f"successes flagged {_pct(c['successes_flagged'])}, first alarm at "
            f"{number(t, ' s', '-')} (median)")


def table(result: Mapping[str, Any], title: str) -> list[str]:
    """A markdown table of every cell."""
    lines = [f"### {title}", "", f"held-out sessions {', '.join(result['folds'])}; seeds "
             f"{len(result['seeds'])}", "",
             "| successes | failures | failures alarmed | false alarms | uncertain | "
             "flagged: failures / successes | first alarm (median s) |",
             "|---|---|---|---|---|---|---|"]
    for c in result["cells"].values():
        t = c["alarm_t_median"]
        asked = "all" if c["successes_asked"] is None else c["successes_asked"]
        lines.append(f"| {asked} ({c['successes_mean']:.1f}) | {c['failures_asked']} | "
                     f"{_pct(c['alarmed_share'])} | {_pct(c['false_alarm_rate'])} | "
                     f"{_pct(c['uncertain_share'])} | {_pct(c['failures_flagged'])} / "
                     f"{_pct(c['successes_flagged'])} | {number(t, missing='-')} |")
    return lines


def targets(result: Mapping[str, Any]) -> list[str]:
    """The learning-curve targets (:data:`TARGETS`: success-only training, a first week's
    labels), met or not, for the cells ``result`` has."""
    out = []
    for t in TARGETS.values():
        c = result["cells"].get(f"{t['successes']}x{t['failures']}")
        if c is None:
            continue
        ok = (c["alarmed_share"] or 0) >= t["alarmed_share"] and \
            (c["false_alarm_rate"] or 0) <= t["false_alarm_rate"] and \
            (c["uncertain_share"] or 0) <= t.get("uncertain_share", 1.0)
        bound = f", uncertain {_pct(c['uncertain_share'])} (<= " \
            f"{_pct(t['uncertain_share'])})" if "uncertain_share" in t else ""
        out.append(f"target: {t['successes']} successes (got {c['successes_mean']:.1f} on "
                   f"average), {t['failures'] or 'no'} failure{'s' if t['failures'] else ''}: "
                   f"failures alarmed {_pct(c['alarmed_share'])} (>= "
                   f"{_pct(t['alarmed_share'])}), false alarms "
                   f"{_pct(c['false_alarm_rate'])} (<= {_pct(t['false_alarm_rate'])}){bound}: "
                   f"{'met' if ok else 'NOT met'}")
    return out
