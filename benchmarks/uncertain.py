"""Out-of-fold figures of the decision policy (the uncertain outcome): repeated stratified
5-fold CV by trial; in each fold a bundle is trained on the other folds (`rcbht train`: its
thresholds fitted there by inner CV, never on the held-out trials) and decides on the held-out
ones. Printed: per checkpoint the share of uncertain outcomes (by reason); trial-level false
alarms on successes and failures alarmed by their end (a confident failure at any checkpoint,
or the anytime alarm; uncertain counts as neither); confident failures with p_failure below
their checkpoint's threshold (must be 0). With ``--noisy``, the held-out successes also as a
1 kHz sensor with 0.02 N / 0.002 N·m noise records them (a proxy for an unseen session):
their false alarms and uncertain share.

    python benchmarks/uncertain.py [DATA] [--repeats 3] [--target-false-alarm 0.01]
                                   [--min-confidence 0.8] [--noisy] [--cache FILE] [--out DIR]

DATA: the HIRO dev data (default ../shared/data/hiro_snap). ``--cache FILE``: the encoded
trials are kept there (a local pickle, not a bundle) for the next run. About 2 minutes per
repeat on 2 cores once encoded (encoding: 3 min, the noisy copies 2 min more)."""

from __future__ import annotations

import argparse
import json
import pickle
import sys
from collections import Counter
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.model_selection import StratifiedKFold

from rcbht_monitor.evaluation import formatting
from rcbht_monitor.features.checkpoints import EncodedTrial, encode_trials
from rcbht_monitor.features.labels import label_of
from rcbht_monitor.features.stream import EVAL_PERIOD
from rcbht_monitor.io.synthetic import at_rate
from rcbht_monitor.learn.bundle import ModelBundle
from rcbht_monitor.learn.training import train_bundle
from rcbht_monitor.learn.uncertainty import MIN_CONFIDENCE, NOVEL, TARGET_FALSE_ALARM, WEAK
from rcbht_monitor.taxonomy import load_config

ROOT = Path(__file__).resolve().parents[1]


def _encoded(data: str, cache: str | None, noisy: bool) -> tuple[list, list | None]:
    """The encoded trials (and, with ``noisy``, the successes' 1 kHz noisy copies, None for
    a failure), from ``cache`` when it holds them."""
    if cache and Path(cache).is_file():
        enc, copies = pickle.loads(Path(cache).read_bytes())
        if copies is not None or not noisy:
            return enc, copies
    else:
        cfg = load_config("online")
        enc = encode_trials([data], cfg, report=lambda w: None, period=EVAL_PERIOD,
                            n_jobs=2, progress=True)
    copies = None
    if noisy:
        cfg = load_config("online")
        copies = [EncodedTrial.of(at_rate(e.trial, 1000.0, seed=k), cfg, EVAL_PERIOD)
                  if label_of(e.trial) == 0 else None for k, e in enumerate(enc)]
    if cache:
        Path(cache).write_bytes(pickle.dumps((enc, copies)))
    return enc, copies


def decide(bundle: ModelBundle, e: EncodedTrial) -> dict[str, Any]:
    """A trial's checkpoint decisions and whether its anytime alarm fires (on its prefix
    table, as the monitor scores it row by row)."""
    verdicts = [bundle.predict_checkpoint(n, cp.encoding, e.pattern)
                for n, cp in e.checkpoints.items()]
    fired = False
    if bundle.anytime is not None and e.prefixes is not None:
        p = [float(bundle.anytime.p_failure_rows(x)[0]) for x in e.prefixes.X]
        fired = bundle.anytime.policy.first_alarm_table(e.prefixes, p) is not None
    return {"verdicts": verdicts, "anytime": fired}


def _below_threshold(bundle: ModelBundle, verdicts: list[dict]) -> int:
    """Confident failures of the checkpoint classifiers below their threshold (a checkpoint
    decided success-only, where a fold's training trials have too few failures, has no
    such threshold: its score is not a probability)."""
    return sum(v["outcome"] == "failure" and name in bundle.decisions
               and v["p_failure"] < bundle.decisions[name].decision.fail_threshold
               for v in verdicts for name in [bundle.model_for(v["checkpoint"])])


def run(enc: list, copies: list | None, repeats: int, target: float,
        min_confidence: float = MIN_CONFIDENCE, seed: int = 0) -> dict[str, Any]:
    """The out-of-fold decisions of every repeat, tallied."""
    cfg = load_config("online")
    y = np.array([label_of(e.trial) for e in enc])
    per: dict[str, Counter] = {}
    trials: Counter = Counter()
    below = 0
    noisy: Counter = Counter()
    for rep in range(repeats):
        folds = StratifiedKFold(5, shuffle=True, random_state=seed + rep)
        for k, (tr, te) in enumerate(folds.split(np.zeros(len(y)), y)):
            bundle = train_bundle([enc[i] for i in tr], cfg, seed=seed,
                                  target_false_alarm=target, min_confidence=min_confidence)
            print(f"repeat {rep} fold {k}: thresholds "
                  + " ".join(f"{c}={d['fail_threshold']:.3f}/{d['novelty_threshold']:.2f}"
                             for c, d in bundle.meta["decision"]["thresholds"].items()),
                  file=sys.stderr, flush=True)
            for i in te:
                d = decide(bundle, enc[i])
                below += _below_threshold(bundle, d["verdicts"])
                _tally(per, trials, y[i], d)
                if copies is not None and copies[i] is not None and rep == 0:
                    _tally({}, noisy, 0, decide(bundle, copies[i]), per_checkpoint=noisy)
    fig = _figures(per, trials, below, noisy, repeats, target)
    return {"min_confidence": min_confidence, **fig}


def _tally(per: dict, trials: Counter, label: int, d: dict, per_checkpoint: Counter | None = None
           ) -> None:
    confident = any(v["outcome"] == "failure" for v in d["verdicts"])
    alarmed = d["anytime"] or confident
    trials[("success", "failure")[label], alarmed] += 1
    trials[("success", "failure")[label], "checkpoint"] += confident
    trials[("success", "failure")[label], "anytime"] += d["anytime"]
    # the previous rule: any verdict with p_failure >= 0.5 latched the alarm
    trials[("success", "failure")[label], "before"] += d["anytime"] or any(
        v["verdict"] == "failure" for v in d["verdicts"])
    for v in d["verdicts"]:
        c = per.setdefault(v["checkpoint"], Counter())
        c["n"] += 1
        c[v["uncertain_reason"] or v["outcome"]] += 1
        if per_checkpoint is not None:
            per_checkpoint["checkpoints"] += 1
            per_checkpoint["uncertain"] += v["outcome"] == "uncertain"


def _figures(per: dict, trials: Counter, below: int, noisy: Counter, repeats: int,
             target: float) -> dict[str, Any]:
    share = partial(formatting.share, digits=6)  # the shares in uncertain.json, rounded

    n_all = sum(c["n"] for c in per.values())
    out: dict[str, Any] = {"repeats": repeats, "target_false_alarm": target, "checkpoints": {
        name: {"n": c["n"], "uncertain": share(c[WEAK] + c[NOVEL], c["n"]),
               WEAK: share(c[WEAK], c["n"]), NOVEL: share(c[NOVEL], c["n"])}
        for name, c in per.items()}}
    out["uncertain"] = share(sum(c[WEAK] + c[NOVEL] for c in per.values()), n_all)
    succ = trials["success", True] + trials["success", False]
    fail = trials["failure", True] + trials["failure", False]
    out["false_alarm"] = share(trials["success", True], succ)
    out["false_alarms"], out["successes"] = trials["success", True], succ
    out["false_alarms_by"] = {"checkpoint": trials["success", "checkpoint"],
                              "anytime": trials["success", "anytime"]}
    out["failures_alarmed"] = share(trials["failure", True], fail)
    out["failures_missed"], out["failures"] = trials["failure", False], fail
    out["confident_below_threshold"] = below
    out["before"] = {"false_alarm": share(trials["success", "before"], succ),
                     "failures_alarmed": share(trials["failure", "before"], fail)}
    if noisy:
        n = noisy["success", True] + noisy["success", False]
        out["noisy_successes"] = {"n": n, "false_alarm": share(noisy["success", True], n),
                                  "false_alarms_by": {k: noisy["success", k]
                                                      for k in ("checkpoint", "anytime")},
                                  "false_alarm_before": share(noisy["success", "before"], n),
                                  "uncertain": share(noisy["uncertain"], noisy["checkpoints"])}
    return out


def report(fig: dict[str, Any]) -> str:
    """The figures as text (percentages)."""
    pct = partial(formatting.percent, missing="-")
    lines = [f"out of fold, {fig['repeats']} x 5-fold CV, target false-alarm rate "
             f"{pct(fig['target_false_alarm'])}, minimum confidence {fig['min_confidence']}",
             f"{'checkpoint':<11}{'n':>6}{'uncertain':>11}{WEAK:>15}{NOVEL:>13}"]
    for name, c in fig["checkpoints"].items():
        lines.append(f"{name:<11}{c['n']:>6}{pct(c['uncertain']):>11}{pct(c[WEAK]):>15}"
                     f"{pct(c[NOVEL]):>13}")
    lines += [f"uncertain, all checkpoints: {pct(fig['uncertain'])}",
              f"false alarms on successes: {fig['false_alarms']} of {fig['successes']} "
              f"({pct(fig['false_alarm'])}; by a confident failure "
              f"{fig['false_alarms_by']['checkpoint']}, by the anytime alarm "
              f"{fig['false_alarms_by']['anytime']})",
              f"failures alarmed by their end: {pct(fig['failures_alarmed'])} "
              f"({fig['failures_missed']} of {fig['failures']} missed)",
              f"confident failures below their threshold: {fig['confident_below_threshold']}",
              f"the previous rule (any p_failure >= 0.5 latches): false alarms "
              f"{pct(fig['before']['false_alarm'])}, failures alarmed "
              f"{pct(fig['before']['failures_alarmed'])}"]
    if "noisy_successes" in fig:
        ns = fig["noisy_successes"]
        lines.append(f"successes at 1 kHz with noise (repeat 0): {ns['n']} trials, false "
                     f"alarms {pct(ns['false_alarm'])} (confident failure "
                     f"{ns['false_alarms_by']['checkpoint']}, anytime "
                     f"{ns['false_alarms_by']['anytime']}), uncertain {pct(ns['uncertain'])} "
                     f"of their checkpoints; previous rule: false alarms "
                     f"{pct(ns['false_alarm_before'])}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", nargs="?", default=str(ROOT.parent / "shared/data/hiro_snap"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--target-false-alarm", type=float, default=TARGET_FALSE_ALARM)
    ap.add_argument("--min-confidence", type=float, default=MIN_CONFIDENCE)
    ap.add_argument("--noisy", action="store_true", help="also the successes with noise")
    ap.add_argument("--cache", help="keep the encoded trials in this file")
    ap.add_argument("--out", help="write uncertain.json and uncertain.txt here")
    args = ap.parse_args(argv)
    enc, copies = _encoded(args.data, args.cache, args.noisy)
    fig = run(enc, copies if args.noisy else None, args.repeats, args.target_false_alarm,
              args.min_confidence)
    text = report(fig)
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "uncertain.json").write_text(json.dumps(fig, indent=1) + "\n")
        (out / "uncertain.txt").write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
