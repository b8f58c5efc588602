"""``rcbht evaluate``: every protocol, and a given bundle's scores."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rcbht_monitor.cli.common import _config, _inputs, _model_config


def cmd_evaluate(args: argparse.Namespace) -> int:
    """'thesis': the thesis's stratified 50/50 split of the SIM trials with training sets grown 1
    success per 4 failures, PT and RT, early and late; 'cv': repeated stratified 5-fold CV
    per domain (SIM, REAL, pooled), SIM->REAL transfer, the majority, HLB-rule and raw-
    signal SVM baselines, and the failure-pattern model. Writes report.md, metrics.json and
    learning-curve PNGs. Every protocol but 'anytime' also gives the operator's latched alarm
    per trial, out of fold (false alarms on successes, failures alarmed and when); 'session':
    leave one recording session out (sessions from the trial names' dates); 'boundary': the
    failures per deviation magnitude (from their names) and the calibration of p_failure per
    checkpoint; 'operator': the latched alarm under cv, session and boundary, without the
    per-checkpoint protocols. 'anytime': the prefix model and its alarm policy by repeated
    CV on the same inputs (HIRO datasets: SIM and REAL apart; any other input: one domain
    named after the labels file, else 'all'; the task's states and contact_force); writes
    anytime.md, anytime.json and figures. With --model instead of a protocol: no training;
    the bundle's verdicts on the given trials, per checkpoint (trials n, accuracy, balanced
    accuracy, success and failure recall) and per trial (the share of success and of failure
    trials that raise the latched alarm: a failure verdict at any checkpoint, or the anytime
    alarm); a table, and metrics.json in --out if given."""
    from collections import Counter

    from tqdm import tqdm

    from rcbht_monitor.evaluation import protocols as ev
    from rcbht_monitor.evaluation.report import write_report

    if args.model is not None:
        return _score_model(args)
    args.protocol = args.protocol or "cv"
    if args.out is None:
        raise ValueError(f"--out DIR is required with --protocol {args.protocol} (or give "
                         "--model MODEL to score a trained bundle)")
    if args.outcome is not None:
        raise ValueError("--outcome applies to --model only (the protocols need both classes)")
    if args.protocol == "anytime":
        return _anytime(args)
    cfg = _config(args)
    encoded = _inputs(args, args.datasets, cfg, training=True, progress=not args.quiet)

    def bar(it, **kw):
        return tqdm(it, disable=args.quiet, **kw)

    metrics: dict = {"data": {"trials": len(encoded), "profile": cfg.profile.name,
                              "seed": args.seed, "datasets": dict(sorted(Counter(
                                  e.trial.dataset for e in encoded).items()))}}
    if args.protocol in ("cv", "all"):
        metrics["cv"] = ev.cv_protocol(encoded, args.repeats, args.seed, not args.no_search, bar)
    if args.protocol in ("thesis", "all"):
        metrics["thesis"] = ev.thesis_protocol(encoded, args.repetitions, args.seed,
                                               not args.no_search, bar)
    metrics.update(_operator_protocols(args, encoded, cfg, bar))
    command = "rcbht " + " ".join(sys.argv[1:]) if sys.argv[0].endswith("rcbht") else \
        f"rcbht evaluate ... --protocol {args.protocol}"
    path = write_report(metrics, args.out, command)
    print(f"wrote {path} and {Path(args.out) / 'metrics.json'}")
    return 0


def _anytime(args: argparse.Namespace) -> int:
    """``rcbht evaluate --protocol anytime``: the inputs as every protocol reads them
    (:func:`_inputs`: folders, bags, ``--labels``), the task's states, profile and contact
    force; HIRO datasets split SIM / REAL, any other input one domain named after the labels
    file (else ``all``)."""
    from rcbht_monitor.evaluation.anytime import SINGLE_DOMAIN
    from rcbht_monitor.evaluation.anytime_report import run_anytime

    cfg = _config(args)
    encoded = _inputs(args, args.datasets, cfg, training=True, progress=not args.quiet,
                      n_jobs=2)
    run_anytime(encoded, args.out, cfg.task, profile=cfg.profile.name, repeats=args.repeats,
                seed=args.seed, progress=not args.quiet, eval_period=args.eval_period,
                domain=Path(args.labels).stem if args.labels else SINGLE_DOMAIN)
    print(f"wrote {Path(args.out) / 'anytime.md'} and {Path(args.out) / 'anytime.json'}")
    return 0


def _operator_protocols(args: argparse.Namespace, encoded: list, cfg, bar) -> dict:
    """The latched-alarm figures of the protocols asked for (evaluation/operator.py,
    shift.py): ``operator`` (stratified CV), ``session``, ``boundary``, ``thesis``."""
    from rcbht_monitor.evaluation import operator as op
    from rcbht_monitor.evaluation import shift
    from rcbht_monitor.features.prefix import prefix_tables

    wanted = OPERATOR_PARTS[args.protocol]
    if not wanted:
        return {}
    tables = {tb.trial_id: tb for tb in prefix_tables(
        [e.trial for e in encoded], cfg.profile.name, progress=not args.quiet, task=cfg.task)}
    search, out = not args.no_search, {}
    if "operator" in wanted:
        out["operator"] = op.operator_cv(encoded, tables, cfg, args.repeats, args.seed,
                                         search=search, progress=bar)
    if "thesis" in wanted:  # beside metrics["thesis"], the thesis protocol's own
        out["thesis_operator"] = op.operator_thesis(encoded, tables, cfg, args.seed, search)
    if "session" in wanted:
        out["session"] = shift.session_protocol(encoded, tables, cfg, args.repeats, args.seed,
                                                search, bar)
    if "boundary" in wanted:
        out["boundary"] = shift.boundary_protocol(out["operator"])
    return out


# the operator-level parts each protocol adds (the latched alarm, out of fold)
OPERATOR_PARTS = {"cv": ("operator",), "thesis": ("thesis",), "session": ("session",),
                  "boundary": ("operator", "boundary"),
                  "operator": ("operator", "session", "boundary"),
                  "all": ("operator", "thesis", "session", "boundary")}


def _score_model(args: argparse.Namespace) -> int:
    """``rcbht evaluate --model``: score a bundle on the trials, no training."""
    from collections import Counter

    from tqdm import tqdm

    from rcbht_monitor.evaluation.bundle_scores import format_scores, score_bundle
    from rcbht_monitor.learn.bundle import load_bundle

    bundle = load_bundle(None if args.model == "default" else args.model, args.task)
    encoded = _inputs(args, args.datasets, _model_config(args, bundle), args.outcome,
                      training=True, progress=not args.quiet)
    scores = score_bundle(bundle, encoded, lambda it: tqdm(
        it, desc="predicting", unit="trial", total=len(encoded), disable=args.quiet))
    print(f"model {bundle.path} (profile {bundle.profile}) on {len(encoded)} trials")
    print(format_scores(scores))
    if args.out is not None:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        datasets = dict(sorted(Counter(e.trial.dataset for e in encoded).items()))
        metrics = {"model": {"path": bundle.path, "sha256": bundle.file_sha256,
                             "profile": bundle.profile},
                   "data": {"trials": len(encoded), "datasets": datasets}, **scores}
        (out / "metrics.json").write_text(json.dumps(metrics, indent=1) + "\n")
        print(f"wrote {out / 'metrics.json'}")
    return 0
