"""The uncertain share against the false alarms for other decision settings:
``NOVELTY_QUANTILE`` x ``MIN_CONFIDENCE``, out of fold, with the operator protocol's folds
(`rcbht evaluate --protocol operator`: stratified 5-fold CV per domain and leave one SIM
session out, repeat ``r`` seeded ``r``). Each fold's models (checkpoint classifiers, anytime
model, its policy and novelty gate) are trained once on its training trials; each setting
then fits the decision thresholds on those training trials alone
(:func:`~rcbht_monitor.learn.uncertainty.fit_decisions`) and decides on the held-out ones.
Printed per protocol and setting: trial-level false alarms on successes and failures alarmed
by their end (a confident failure at any checkpoint, or the anytime alarm), mean (worst
repeat), and the share of checkpoint verdicts uncertain (weak evidence, novel input).

    python benchmarks/uncertain_sweep.py [DATA] [--repeats 3] [--quantiles 0.98,0.99]
                                         [--floors 0.8,0.7,0.6] [--out FILE.json]

About 4 minutes per repeat on 2 cores (SIM, REAL, session), plus the encoding."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rcbht_monitor.evaluation import operator as op
from rcbht_monitor.evaluation import shift
from rcbht_monitor.features.checkpoints import EncodedTrial, encode_trials
from rcbht_monitor.features.counts import FeatureSpec
from rcbht_monitor.features.labels import domain_of, failure_class_of, label_of
from rcbht_monitor.features.prefix import PrefixTable, prefix_tables
from rcbht_monitor.learn.prefix_model import PrefixModel
from rcbht_monitor.learn.training import train_checkpoints, training_view
from rcbht_monitor.learn.uncertainty import (
    K_NEIGHBOURS,
    NOVEL,
    TARGET_FALSE_ALARM,
    WEAK,
    NoveltyScorer,
    fit_decisions,
)
from rcbht_monitor.taxonomy import load_config

ROOT = Path(__file__).resolve().parents[1]
Held = list[tuple[int, list[tuple[str, float, float]], bool]]  # label, (model, p, novelty), alarm


def held_out(train: Sequence[EncodedTrial], test: Sequence[EncodedTrial],
             tables: dict[str, PrefixTable], cfg: Any, seed: int) -> tuple[Any, Held]:
    """Train a fold's models; the training view and, per held-out trial, its label, each
    checkpoint's (classifier, p_failure, novelty) and whether the anytime alarm fires."""
    models, info = train_checkpoints(list(train), cfg, seed)
    prefix = PrefixModel(seed, profile=cfg.profile.name).fit(
        [tables[e.trial.id] for e in train])
    view, raw = training_view(list(train), models, info, prefix.oof_alarm_)
    novelty = {c: NoveltyScorer.of(raw[c], K_NEIGHBOURS) for c in raw}
    rows: Held = []
    for e in test:
        cps = []
        for name, cp in e.checkpoints.items():
            use = info[name].get("fallback") or name
            x = np.asarray(FeatureSpec.from_dict(info[use]["spec"]).vector(cp.encoding), float)
            cps.append((use, round(float(models[use].p_failure(x)), 6),
                        round(float(novelty[use].scores(x)[0]), 6)))
        tb = tables[e.trial.id]
        rows.append((label_of(e.trial), cps,
                     prefix.policy.first_alarm_table(tb, prefix.p_table(tb)) is not None))
    return view, rows


def count(view: Any, rows: Held, quantile: float, floor: float, acc: dict[str, int]) -> None:
    """Add one fold's figures under one setting to ``acc``."""
    fitted = fit_decisions(view, TARGET_FALSE_ALARM, quantile, floor)
    for label, cps, alarm in rows:
        dec = [fitted[c].decide(p, n) for c, p, n in cps]
        alarmed = alarm or any(o == "failure" for o, _ in dec)
        acc["verdicts"] += len(dec)
        acc["uncertain"] += sum(o == "uncertain" for o, _ in dec)
        acc[WEAK] += sum(r == WEAK for _, r in dec)
        acc[NOVEL] += sum(r == NOVEL for _, r in dec)
        acc["successes" if label == 0 else "failures"] += 1
        acc["false_alarms" if label == 0 else "alarmed"] += int(alarmed)


def splits(protocol: str, items: Sequence[EncodedTrial], seed: int) -> op.Splits:
    y = np.array([label_of(e.trial) for e in items])
    if protocol == "session":
        sess = shift.sessions([e.trial.name for e in items],
                              [domain_of(e.trial.dataset) for e in items])
        strata = [failure_class_of(e.trial) or str(label_of(e.trial)) for e in items]
        return shift.session_splits(sess, y, strata, seed)[0]
    return op.stratified_splits(y, 5, seed)


def summarise(reps: Sequence[dict[str, int]]) -> dict[str, float]:
    fa = [a["false_alarms"] / a["successes"] for a in reps]
    hit = [a["alarmed"] / a["failures"] for a in reps]
    share = (lambda key: float(np.mean([a[key] / a["verdicts"] for a in reps])))  # noqa: E731
    return {"false_alarm_rate": float(np.mean(fa)), "false_alarm_worst": max(fa),
            "alarmed_share": float(np.mean(hit)), "alarmed_worst": min(hit),
            "uncertain": share("uncertain"), WEAK: share(WEAK), NOVEL: share(NOVEL)}


def sweep(items: Sequence[EncodedTrial], tables: dict[str, PrefixTable], cfg: Any,
          protocol: str, repeats: int, quantiles: Sequence[float], floors: Sequence[float]
          ) -> dict[tuple[float, float], dict[str, float]]:
    keys = [(q, f) for q in quantiles for f in floors]
    per_rep = []
    for r in range(repeats):
        acc = {k: dict.fromkeys(("verdicts", "uncertain", WEAK, NOVEL, "successes",
                                 "failures", "false_alarms", "alarmed"), 0) for k in keys}
        for tr, te in splits(protocol, items, r):
            view, rows = held_out([items[i] for i in tr], [items[i] for i in te], tables, cfg,
                                  r)
            for q, f in keys:
                count(view, rows, q, f, acc[(q, f)])
        per_rep.append(acc)
    return {k: summarise([a[k] for a in per_rep]) for k in keys}


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",")]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", nargs="?", default=str(ROOT.parent / "shared/data/hiro_snap"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quantiles", type=_floats, default=[0.98, 0.99, 0.995])
    ap.add_argument("--floors", type=_floats, default=[0.8, 0.7, 0.6])
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    cfg = load_config("online")
    encoded = encode_trials([args.data], cfg, report=lambda w: None, require_outcome=True)
    tables = {tb.trial_id: tb for tb in prefix_tables([e.trial for e in encoded],
                                                      cfg.profile.name, task=cfg.task)}
    out = {}
    for name, dom, protocol in (("stratified CV", "SIM", "cv"), ("stratified CV", "REAL", "cv"),
                                ("leave one session out", "SIM", "session")):
        items = [e for e in encoded if domain_of(e.trial.dataset) == dom]
        res = sweep(items, tables, cfg, protocol, args.repeats, args.quantiles, args.floors)
        for (q, f), s in res.items():
            out[f"{name} {dom} quantile={q} min_confidence={f}"] = s
            print(f"{name}, {dom}, NOVELTY_QUANTILE {q}, MIN_CONFIDENCE {f}: false alarms "
                  f"{100 * s['false_alarm_rate']:.1f} % ({100 * s['false_alarm_worst']:.1f}), "
                  f"alarmed by end {100 * s['alarmed_share']:.1f} % "
                  f"({100 * s['alarmed_worst']:.1f}), uncertain {100 * s['uncertain']:.1f} % "
                  f"(weak {100 * s[WEAK]:.1f}, novel {100 * s[NOVEL]:.1f})", flush=True)
    if args.out:
        args.out.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
