"""What the commands share: the input warnings, the task's configuration, the one-trial and
many-trial loaders, the printed verdict."""

from __future__ import annotations

import argparse
import json
import sys


class WarningReport:
    """Collects trial warnings; prints each one (``-v``) or a summary per kind at the end."""

    def __init__(self) -> None:
        self.verbose = False
        self.seen: dict[str, list] = {}

    def __call__(self, w) -> None:
        if self.verbose:
            print(f"{getattr(w, 'severity', 'warning')}: {w}", file=sys.stderr)
        elif getattr(w, "severity", "warning") != "info":
            self.seen.setdefault(getattr(w, "code", "warning"), []).append(w)

    def flush(self) -> None:
        for code, items in self.seen.items():
            if len(items) <= 3:
                for w in items:
                    print(f"warning: {w}", file=sys.stderr)
            else:
                print(f"warning: {len(items)} trials [{code}], e.g. {items[0]} "
                      "(add -v to list them all)", file=sys.stderr)
        self.seen.clear()


_warn = WarningReport()


def _config(args: argparse.Namespace):
    """The taxonomy configuration of ``--task`` and ``--profile``."""
    from rcbht_monitor.taxonomy import load_config

    return load_config(args.profile, args.task)


def _load(args: argparse.Namespace):
    """The one trial ``args.trial`` names (a trial folder, a bag of one trial, ``BAG#n``),
    read by ``--task`` and the topics given, at the task's sample period as the monitor
    encodes it (:func:`~rcbht_monitor.io.trials.at_period`)."""
    from rcbht_monitor.io.labels import read_labels
    from rcbht_monitor.io.loading import load_trial_input
    from rcbht_monitor.io.trials import at_period

    task = _config(args).task
    labels = read_labels(args.labels) if getattr(args, "labels", None) else None
    trial = load_trial_input(args.trial, task, args.wrench_topic, args.state_topic, _warn,
                             labels)
    for w in trial.warnings:
        _warn(w)
    return at_period(trial, task.sample_period)


def _inputs(args: argparse.Namespace, paths: list[str], cfg, outcome: str | None = None,
            training: bool = False, **kw) -> list:
    """The encoded trials of ``paths`` and ``--labels`` (bags read with ``--wrench-topic`` /
    ``--state-topic``); ``training``: every trial needs an outcome.

    Raises:
        ValueError: no input given, --outcome with --labels, or no trial found.
        LabelError, BagError: as :func:`~rcbht_monitor.io.sources.find_inputs`.
    """
    from rcbht_monitor.features.checkpoints import encode_trials
    from rcbht_monitor.io.labels import read_labels
    from rcbht_monitor.io.sources import nothing_found

    if not paths and not args.labels:
        raise ValueError("give trial folders, datasets or bags, or --labels LABELS.csv")
    if args.labels and outcome:
        raise ValueError("--outcome and --labels exclude each other (the labels file gives "
                         "each trial's outcome)")
    labels = read_labels(args.labels) if args.labels else None
    encoded = encode_trials(paths, cfg, outcome, _warn, labels=labels,
                            wrench_topic=args.wrench_topic, state_topic=args.state_topic,
                            require_outcome=training, **kw)
    if not encoded:
        raise ValueError(nothing_found(paths))
    return encoded


def _check_classes(encoded: list, cfg) -> list[str]:
    """Lines saying which checkpoints fall back to the end classifier for too few trials of a
    class, or that the bundle is success-only (no failure labelled). Raises ValueError when
    nothing can be trained (no success, or no failure and too few successes)."""
    from collections import Counter

    from rcbht_monitor.features.labels import label_of
    from rcbht_monitor.learn.success_only import MIN_SUCCESSES
    from rcbht_monitor.learn.training import MIN_PER_CLASS, check_outcomes

    def counts(name: str) -> dict[str, int]:
        c = Counter(label_of(e.trial) for e in encoded if name in e.checkpoints)
        return {"success": c[0], "failure": c[1]}

    check_outcomes(encoded)
    end = counts("end")
    if not end["failure"]:
        return [f"note: no failure labelled: a success-only bundle ({end['success']} "
                "successes; a checkpoint unlike every success is a failure; no anytime alarm)"]
    out = []
    for name in cfg.task.states:
        c = counts(name)
        if min(c.values()) < MIN_PER_CLASS:
            out.append(f"{name} ({c['success']} successes, {c['failure']} failures reach it)")
    if out:
        how = ("decide success-only (too few failures for a classifier)"
               if end["success"] >= MIN_SUCCESSES else "fall back to the end classifier")
        return [f"note: a checkpoint needs {MIN_PER_CLASS} trials of each class reaching it; "
                f"these {how}: {'; '.join(out)}"]
    return []


def _model_config(args: argparse.Namespace, bundle):
    """The bundle's taxonomy configuration with ``--task``'s topics (the bundle was checked
    to be of that task) when given."""
    from rcbht_monitor.taxonomy import load_config

    return load_config(bundle.profile, args.task) if args.task else bundle.config


def _print_verdict(v: dict, as_json: bool, latency: bool = False) -> None:
    """One verdict: a JSON line (``rcbht predict`` schema) or a table row."""
    if as_json:
        print(json.dumps(v), flush=True)
        return
    why = f"  ({v['failure_class']})" if v["failure_class"] else ""
    if v.get("uncertain_reason"):
        why = f"  {v['uncertain_reason']}: leans {v['verdict']}{why}"
    if v.get("novelty") is not None:
        why = f"  novelty={v['novelty']:.2f}{why}"
    if v["checkpoint"] == "alarm":
        why = f"  at t={v['t']:.2f} s"
    tail = f"  [{v.get('latency_ms') or 0:.1f} ms]" if latency else ""
    if v.get("flags"):
        tail += f"  {'' if v.get('complete', True) else 'incomplete, '}flags: " \
                + "; ".join(v["flags"])
    print(f"{v['trial']:<60} {v['checkpoint']:<10} {v.get('outcome', v['verdict']):<9} "
          f"p_failure={v['p_failure']:.3f}{why}{tail}", flush=True)
