"""``rcbht``: encode, plot, train, predict, evaluate, replay and convert trials."""

from __future__ import annotations

import argparse
import inspect
import json
import os
import sys
from pathlib import Path

from rcbht_monitor import __version__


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
    from rcbht_monitor.io.trials import load_trial

    trial = load_trial(args.trial, task=_config(args).task)
    for w in trial.warnings:
        _warn(w)
    return trial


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
        raise ValueError("no trials found under the given paths")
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


def cmd_encode(args: argparse.Namespace) -> int:
    """Encode a trial folder (R_Torques.dat + R_State.dat) into primitives, motion composites,
    low- and high-level behaviours."""
    from rcbht_monitor.io.reference_format import write_reference
    from rcbht_monitor.io.serialize import encoding_dict
    from rcbht_monitor.taxonomy import encode

    trial = _load(args)
    enc = encode(trial.t, trial.wrench, trial.states(), config=_config(args))
    out = Path(args.out)
    if args.format == "reference":
        files = write_reference(enc, out)
        print(f"{trial.id}: wrote {len(files)} files under {out}")
    else:
        out.mkdir(parents=True, exist_ok=True)
        path = out / "encoding.json"
        path.write_text(json.dumps(encoding_dict(enc, trial.id), indent=1))
        print(f"{trial.id}: wrote {path}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    """One panel per axis: signal, primitive line fits, MC labels above, LLB labels below, state
    bands; per state the model's verdict and p_failure at its end, the end verdict, and the
    anytime alarm (a dashed line) if one fires."""
    from rcbht_monitor.learn.bundle import load_bundle
    from rcbht_monitor.viz.trial import plot_trial

    trial = _load(args)
    bundle = load_bundle(args.model, args.task)
    path = plot_trial(trial, args.output, profile=args.profile, bundle=bundle)
    print(f"{trial.id}: wrote {path}")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    """Encode the given trials and train one classifier per checkpoint (the task's states, then
    end; hyper-parameters by inner CV) plus the failure-pattern model (when the labels
    file's failure_class column or the HIRO names give two classes or more); write a model
    bundle. The outcome comes from --labels, else from the HIRO dataset name (*_SUCCESS* /
    *_ERROR* / *FAIL*), unless --outcome is given. A checkpoint reached by fewer than 3
    trials of a class falls back to the end classifier (printed)."""
    from tqdm import tqdm

    from rcbht_monitor.features.stream import EVAL_PERIOD
    from rcbht_monitor.learn.augment import NoiseAugment
    from rcbht_monitor.learn.training import train_bundle

    cfg = _config(args)
    augment = NoiseAugment(args.augment_noise, seed=args.seed)
    period = None if args.no_anytime else EVAL_PERIOD  # one pass: checkpoints and prefixes
    encoded = _inputs(args, args.datasets, cfg, args.outcome, training=True,
                      progress=not args.quiet, period=period, n_jobs=2)
    for line in _check_classes(encoded, cfg):
        print(line, file=sys.stderr)
    bundle = train_bundle(encoded, cfg, seed=args.seed, search=not args.no_search,
                          anytime=not args.no_anytime, augment=augment, n_jobs=2,
                          target_false_alarm=args.target_false_alarm,
                          min_confidence=args.min_confidence,
                          progress=lambda it: tqdm(list(it), desc="training", unit="checkpoint",
                                                   disable=args.quiet))
    sha = bundle.save(args.output)
    meta = bundle.meta
    print(f"trained on {meta['training']['trials']} trials "
          f"({', '.join(f'{k}: {v}' for k, v in meta['training']['datasets'].items())}), "
          f"taxonomy profile {meta['taxonomy_profile']}, seed {args.seed}")
    for name, info in meta["checkpoints"].items():
        c = info["trained_on"]
        how = ("falls back to the end classifier (too few trials of a class)"
               if info["fallback"] else "success-only: unlike every success"
               if info.get("decision") == "success-only" else
               f"{info['params'].get('svc__kernel')} SVM {info['params']}")
        print(f"  {name:<10} {c['success']:>4} successes {c['failure']:>4} failures  {how}")
    aug = meta["training"]["augment"]
    if aug:
        rows = sum(i.get("augmented_rows", 0) for i in meta["checkpoints"].values())
        print(f"  noise augmentation: {aug['copies'] * (1 + bool(aug['rates']))} copies per "
              f"trial, {rows} rows added to the checkpoint classifiers")
    if meta["failure_classes"]:
        print(f"  failure patterns: {len(meta['failure_classes']['classes'])} classes")
    if meta["anytime"]:
        print("  " + anytime_policy_line(meta["anytime"]))
    dec = meta["decision"]
    lines = _success_only_lines(dec) if dec.get("kind") == "success-only" else \
        _decision_lines(dec) + (_success_only_lines(dec["success_only"], mixed=True)
                                if dec.get("success_only") else [])
    for line in lines:
        print(line)
    print(f"wrote {args.output} (sha256 {sha})")
    return 0


def anytime_policy_line(anytime: dict) -> str:
    """The anytime alarm policy of a bundle's ``anytime`` metadata, in one line."""
    pol = anytime["policy"]
    return (f"anytime alarm, after first contact only: p_failure >= "
            f"{pol['threshold_first_state']:.6g} in the first state, >= "
            f"{pol['threshold_later']:.6g} in later states, for {pol['k']} evaluation(s) in a "
            f"row, every {anytime['eval_period']} s" + _gate_words(pol))


def _gate_words(pol: dict) -> str:
    """The novelty gate of an anytime policy's metadata, as the end of its line."""
    thr = pol.get("novelty_threshold")
    return "" if thr is None else f"; a prefix of novelty above {thr:.6g} never alarms"


def _decision_lines(dec: dict) -> list[str]:
    """What ``rcbht train`` says about the fitted decision policy and its out-of-fold
    figures on the training trials."""
    oof = dec["out_of_fold"]
    lines = [f"  decisions (target trial-level false alarms {100 * dec['target_false_alarm']:g} "
             f"%; novelty: RMS distance to the k-th nearest training trial, k = {dec['k']}, "
             f"threshold at its {100 * dec['novelty_quantile']:g} % leave-one-out quantile):"]
    for name, thr in dec["thresholds"].items():
        c = oof["checkpoints"][name]
        lines.append(f"    {name:<10} failure if p_failure >= {thr['fail_threshold']:.4f}, "
                     f"novel above {thr['novelty_threshold']:.3f}; uncertain "
                     f"{100 * c['uncertain']:.1f} % of {c['n']} (weak evidence "
                     f"{100 * c['weak-evidence']:.1f} %, novel {100 * c['novel-input']:.1f} %)")
    lines.append(f"    out of fold on the training trials: uncertain {100 * oof['uncertain']:.1f} "
                 f"% of checkpoints, false alarms {oof['false_alarms']} of {oof['successes']} "
                 f"successes ({100 * oof['false_alarm']:.1f} %), failures alarmed by their end "
                 f"{100 * oof['failures_alarmed']:.1f} % of {oof['failures']} (held-out figures: "
                 "benchmarks/uncertain.py, docs/evaluation.md)")
    return lines


def _success_only_lines(dec: dict, mixed: bool = False) -> list[str]:
    """What ``rcbht train`` says about a success-only decision policy (``mixed``: of the
    checkpoints the labels do not support, beside supervised ones)."""
    oos = dec["out_of_sample"]
    which = f" of {', '.join(dec['checkpoints'])}" if mixed else ""
    return [f"  success-only decisions{which} (target trial-level false alarms "
            f"{100 * dec['target_false_alarm']:g} %): per checkpoint the standardised log "
            f"distance z to the nearest training success (k = {dec['k']}); failure at z >= "
            f"{dec['threshold']:.3f}, uncertain at z >= {dec['warn']:.3f}",
            f"    calibrated out of sample on {dec['successes']} successes of "
            f"{dec['groups']} recording groups ({dec['out_of_group']} against the other "
            f"groups, the rest leave one out): {oos['false_alarms']} of them would alarm, "
            f"{oos['uncertain_trials']} be uncertain{'' if mixed else '; no anytime alarm'} "
            "(held-out figures: benchmarks/learning_curve.py, docs/first-day.md)"]


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Propose per-axis gradient thresholds for a task from its success trials: the
    raw-segment slopes (independent of the thresholds) give each threshold by --rule
    (shares: each label class keeps its share in the HIRO profile; scale: the HIRO ladder
    times one factor per axis), and the trials' peak contact deviation gives contact_force.
    Writes a copy of the task file with them as its default profile 'calibrated' (the other
    profiles unchanged) and a PNG of the slope histograms with the thresholds
    (docs/tasks.md, "Calibrating the thresholds")."""
    from rcbht_monitor.features.calibration import calibrate_trials, describe, success_trials
    from rcbht_monitor.io.labels import read_labels
    from rcbht_monitor.io.sources import find_inputs
    from rcbht_monitor.taxonomy import load_config, load_task
    from rcbht_monitor.taxonomy.calibration import calibrated_task_text, pool
    from rcbht_monitor.viz.calibration import plot_slopes

    cfg = load_config(None, args.task)
    out = Path(args.output)
    png = Path(args.plot) if args.plot else out.with_suffix(".png")
    for path in (out, png):
        if path.exists() and not args.force:
            raise FileExistsError(f"{path} exists; give another name or --force")
    if not args.trials and not args.labels:
        raise ValueError("give trial folders, datasets or bags, or --labels LABELS.csv")
    refs = find_inputs(args.trials, cfg.task, read_labels(args.labels) if args.labels else None,
                       args.wrench_topic, args.state_topic, _warn)
    trials = [r.load(cfg.task, args.outcome) for r in refs]
    used = success_trials(trials, cfg)
    for w in (w for t in used for w in t.warnings):
        _warn(w)
    cal, measures = calibrate_trials(used, cfg, args.rule)
    source = Path(cfg.task.path).name
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        tmp.write_text(calibrated_task_text(cfg.task, cal, source, describe(measures)))
        load_config(None, load_task(tmp))  # what every command and node will read
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    ref = cfg.profile.thresholds
    plot_slopes(pool([m.slopes for m in measures], cfg.axes), cal, png, ref,
                f"{cfg.task.name}: rule '{cal.rule}', {describe(measures)}")
    print(f"{describe(measures)}; rule '{cal.rule}'; thresholds [pimp, bpos, mpos, spos], and "
          f"their ratio to profile {cfg.profile.name!r} of {source}:")
    for ax, thr in cal.thresholds.items():
        ratio = " ".join(f"{r:.2f}" for r in cal.ratios(ref)[ax])
        print(f"  {ax}  {cal.segments[ax]:>6} segments  "
              f"[{', '.join(f'{v:.4g}' for v in thr)}]  x {ratio}")
    print(f"  contact_force {cal.contact_force:.4g} N (was {cfg.task.contact_force:g}); "
          "segmenter ss_cutoff " + " ".join(f"{ax} {v:.3g}" for ax, v in cal.ss_cutoff.items())
          + f" after {cal.iterations} segmentations"
          + ("" if cal.converged else " (NOT converged: the thresholds still move)"))
    print(f"wrote {out} (default profile 'calibrated') and {png}")
    return 0


def _model_config(args: argparse.Namespace, bundle):
    """The bundle's taxonomy configuration with ``--task``'s topics (the bundle was checked
    to be of that task) when given."""
    from rcbht_monitor.taxonomy import load_config

    return load_config(bundle.profile, args.task) if args.task else bundle.config


def cmd_predict(args: argparse.Namespace) -> int:
    """Print one verdict per trial and checkpoint reached, and the trial's anytime alarm when one
    fires: its outcome (success, failure, uncertain), p_failure and novelty. With --json, one
    JSON line each: {trial, checkpoint, verdict, p_failure, failure_class, outcome, novelty,
    uncertain_reason}; an alarm has checkpoint 'alarm' and t, its message time (s from the
    first sample)."""
    from rcbht_monitor.learn.bundle import load_bundle

    bundle = load_bundle(args.model, args.task)  # refused unless trained for --task
    encoded = _inputs(args, args.paths, _model_config(args, bundle), args.outcome)
    for et in encoded:
        for v in bundle.predict_trial(et):
            _print_verdict(v, args.json)
    return 0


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
    from rcbht_monitor.evaluation.anytime import SINGLE_DOMAIN, run_anytime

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


def cmd_replay(args: argparse.Namespace) -> int:
    """Start the wrench player, segmenter, composer and failure monitor in this process on a
    private ROS domain, replay the trials (folders or bags) and print every verdict as it
    arrives over DDS, with its wall-clock latency from the state message."""
    from rcbht_monitor.nodes.replay import replay
    from rcbht_monitor.online.monitor import verdict_record

    if args.task:
        from rcbht_monitor.learn.bundle import load_bundle

        load_bundle(args.model, args.task)  # refused here, before any node starts
    for v in replay(args.trials, args.model, args.rate, args.domain, task=args.task):
        rec = verdict_record(v)
        rec.setdefault("latency_ms", None)
        rec["complete"] = v.get("complete", True)
        rec["flags"] = v.get("flags", [])
        _print_verdict(rec, args.json, latency=True)
    return 0


def cmd_labels(args: argparse.Namespace) -> int:
    """List every trial found under the paths (a bag's trials as <bag>#<n>) in a new labels file,
    with paths relative to it and the outcome empty -- except where the name gives it (HIRO
    datasets *_SUCCESS* / *_ERROR*, and then a SIM failure's deviation pattern as
    failure_class). Fill in success or failure, then train with --labels. Never overwrites
    a file."""
    from rcbht_monitor.io.labels import write_labels
    from rcbht_monitor.io.sources import find_inputs, template_rows

    out = Path(args.output)
    if out.exists():  # before reading every bag
        raise FileExistsError(f"{out} exists; give a new file name (a labels file is never "
                              "overwritten)")
    refs = find_inputs(args.paths, _config(args).task, None, args.wrench_topic,
                       args.state_topic, _warn)
    if not refs:
        raise ValueError("no trials found under the given paths")
    rows = template_rows(refs, out.parent)
    write_labels(out, rows)
    named = sum(o is not None for _, o, _ in rows)
    print(f"wrote {out}: {len(rows)} trials, {named} outcomes prefilled from their names (HIRO "
          f"datasets *_SUCCESS* / *_ERROR*); fill in the {len(rows) - named} empty ones "
          "(success or failure), then: rcbht train "
          + (f"--task {args.task} " if args.task else "") + f"--labels {out} -o MODEL.npz")
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    """Run the trial_recorder node until Ctrl-C: record the task's wrench and state topics
    into FOLDER, one rosbag2 MCAP bag per trial (named by its start time), each appended to
    FOLDER/LABELS.csv with an empty outcome (fill it in, or publish success|failure[:class]
    on rcbht/label after a trial), then: rcbht train --task TASK --labels FOLDER/LABELS.csv.
    A trial running at Ctrl-C is closed and noted incomplete. On the ROS domain of
    ROS_DOMAIN_ID (default 0)."""
    from rcbht_monitor.nodes.trial_recorder import main as record

    params = {"output": str(Path(args.folder).resolve()),
              "task": str(Path(args.task).resolve()) if args.task else "",
              "labels": str(not args.no_labels).lower()}
    return record(["rcbht-record", "--ros-args",
                   *[x for k, v in params.items() for x in ("-p", f"{k}:={v}")]])


def cmd_convert(args: argparse.Namespace) -> int:
    """Write a trial folder as a rosbag2 bag (MCAP) with /wrench (WrenchStamped),
    /controller_state (String) and /rcbht/trial, which `ros2 bag play` and the wrench
    player accept."""
    from rcbht_monitor.io.bags import convert

    out = convert(args.trial, args.output)
    print(f"wrote {out} (topics /wrench, /controller_state, /rcbht/trial; MCAP)")
    return 0


def cmd_demo_task(args: argparse.Namespace) -> int:
    """Write the synthetic press_fit_demo task into FOLDER as a new user brings one: task.yaml
    (three states named Reach, PressFit, Release; topics /ft/wrench and /cell/state; a 1
    kHz sensor; forces ten times HIRO's), two recording sessions as rosbag2 bags of back-
    to-back trials (MCAP and sqlite3) and labels.csv. README, 'Your own task', walks
    through it."""
    from rcbht_monitor.io.synthetic import write_press_fit_demo

    paths = write_press_fit_demo(args.folder, trials=args.trials, seed=args.seed)
    print(f"wrote {paths['task']} (task press_fit_demo: states Reach, PressFit, Release; "
          "topics /ft/wrench, /cell/state; 1 kHz)")
    print(f"wrote {paths['bags']}/session-1 (MCAP) and session-2 (sqlite3), {args.trials} "
          "trials each")
    print(f"wrote {paths['labels']} (the outcome of every trial)")
    return 0


class _Subcommands:
    """``add_subparsers()`` whose every subcommand gets the options of ``parents``."""

    def __init__(self, action, parents: list[argparse.ArgumentParser]) -> None:
        self.action, self.parents = action, parents

    def add_parser(self, name: str, **kw) -> argparse.ArgumentParser:
        return self.action.add_parser(name, parents=self.parents, **kw)

    def command(self, func, help: str, **defaults) -> argparse.ArgumentParser:
        """The subcommand run by ``func`` (``cmd_demo_task``: ``demo-task``), described by its
        docstring."""
        name = func.__name__.removeprefix("cmd_").replace("_", "-")
        sp = self.add_parser(name, help=help, description=inspect.cleandoc(func.__doc__ or ""))
        sp.set_defaults(func=func, **defaults)
        return sp


def build_parser() -> argparse.ArgumentParser:
    from rcbht_monitor.learn.augment import (
        COPIES,
        FORCE_NOISE,
        MOMENT_NOISE,
        RATES,
        SENSOR_FORCE_NOISE,
        SENSOR_MOMENT_NOISE,
    )
    from rcbht_monitor.learn.success_only import TARGET_SUCCESS_ONLY
    from rcbht_monitor.learn.uncertainty import MIN_CONFIDENCE, TARGET_FALSE_ALARM
    from rcbht_monitor.taxonomy.calibration import RULES

    p = argparse.ArgumentParser(
        prog="rcbht",
        description="RCBHT force/torque taxonomy and failure monitor for snap assemblies.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    verbose_help = "print every input warning and note (default: a summary per kind)"
    p.add_argument("-v", "--verbose", action="store_true", help=verbose_help)
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    # -v after the command as well; SUPPRESS keeps a -v given before it
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS,
                        help=verbose_help)
    sub = _Subcommands(p.add_subparsers(dest="command", required=True, metavar="COMMAND"),
                       [common])

    def trial_args(sp):
        sp.add_argument("trial", help="trial folder")

    def output_arg(sp, what: str):
        sp.add_argument("-o", "--output", required=True, help=what)

    def model_arg(sp, what: str = "model bundle (default: the shipped one)"):
        sp.add_argument("--model", help=what)

    def task_arg(sp):
        sp.add_argument("--task", metavar="TASK", help="task file (YAML: states, sample "
                        "period, thresholds, topics; default: the shipped hiro_snap task); "
                        "a model bundle given must have been trained for it")

    inputs_help = ("HIRO trial folders, dataset folders (or a folder of datasets), rosbag2 "
                   "bags (MCAP or sqlite3: a bag folder or its .mcap / .db3 file; split into "
                   "trials <bag>#<n> by the task's states) or folders of bags")

    def input_args(sp, dest: str, labels_help: str, note: str = " (optional with --labels)"):
        sp.add_argument(dest, nargs="*", metavar="PATH", help=inputs_help + note)
        sp.add_argument("--labels", metavar="LABELS.csv", help=labels_help + " (CSV: "
                        "trial,outcome[,failure_class], paths relative to the CSV, "
                        "outcome success|failure, <bag>#<n> one trial of a bag; rcbht labels "
                        "writes a template; docs/tasks.md)")
        topic_args(sp)

    def topic_args(sp):
        sp.add_argument("--wrench-topic", metavar="TOPIC", help="the bags' wrench topic "
                        "(geometry_msgs/msg/WrenchStamped; default: the task's topics.wrench)")
        sp.add_argument("--state-topic", metavar="TOPIC", help="the bags' controller-state "
                        "topic (std_msgs/msg/String; default: the task's topics.state)")

    def profile_arg(sp):
        task_arg(sp)
        sp.add_argument("--profile", help="gradient-threshold profile of the task (hiro_snap: "
                        "'reference' reproduces the original, moment scale chosen from the "
                        "whole trial; 'online' is causal; default: the task's default_profile, "
                        "online for hiro_snap)")

    e = sub.command(cmd_encode, "encode a trial folder into the taxonomy layers")
    trial_args(e)
    e.add_argument("--format", choices=("reference", "json"), default="reference",
                   help="'reference': the original tool's Segments/Composites/llBehaviors/"
                        "hlBehaviors text files (diff them against it; with --profile "
                        "reference they are the original's); 'json': one "
                        "encoding.json, schema rcbht.encoding/1 (rcbht_monitor/io/serialize.py)")
    e.add_argument("--out", required=True, help="output folder (created)")
    profile_arg(e)

    pl = sub.command(cmd_plot, "draw the layers of a trial (thesis Fig. A.5 view)")
    trial_args(pl)
    output_arg(pl, "PNG file to write")
    model_arg(pl, "model bundle whose verdicts to show (default: the shipped one)")
    profile_arg(pl)

    tr = sub.command(cmd_train, "train a model bundle (one SVM per checkpoint)")
    input_args(tr, "datasets", "train on exactly the trials this file labels",
               " (optional with --labels; given with it, every trial found must be labelled)")
    output_arg(tr, "bundle file to write (.npz)")
    profile_arg(tr)
    tr.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    tr.add_argument("--outcome", choices=("success", "failure"),
                    help="outcome of every trial given (overrides the dataset names)")
    tr.add_argument("--no-search", action="store_true",
                    help="skip the inner-CV hyper-parameter search (linear SVM, C=1)")
    tr.add_argument("--no-anytime", action="store_true",
                    help="no anytime (in-state alarm) model: the monitor then gives only the "
                         "end-of-state verdicts")
    tr.add_argument("--augment-noise", type=int, default=0, metavar="K",
                    help="the checkpoint classifiers also train on 2K noisy copies of every "
                         f"trial: K at the task's period with noise k/K of {FORCE_NOISE} N / "
                         f"{MOMENT_NOISE} N·m per sample, K as a "
                         f"{' or '.join(f'{r:g}' for r in RATES)} Hz sensor with k/K of "
                         f"{SENSOR_FORCE_NOISE} N / {SENSOR_MOMENT_NOISE} N·m averaged to the "
                         "period; a trial's copies weigh as much as the "
                         "trial (robustness to sensor noise and rate: "
                         f"rcbht_monitor/learn/augment.py; {COPIES} is what docs/evaluation.md "
                         "measures); default 0: none")
    tr.add_argument("--target-false-alarm", type=float, default=None,
                    metavar="RATE",
                    help="trial-level false-alarm rate the confident-failure thresholds are "
                         "fitted for, jointly over the checkpoints and the anytime alarm, on "
                         "out-of-fold scores of the training trials (default "
                         f"{TARGET_FALSE_ALARM}; a success-only bundle, trained without "
                         f"failures: on leave-one-session-out scores, default "
                         f"{TARGET_SUCCESS_ONLY}); below the thresholds a verdict is uncertain")
    tr.add_argument("--min-confidence", type=float, default=MIN_CONFIDENCE, metavar="P",
                    help="the lowest p_failure a confident failure verdict may have, whatever "
                         f"the fit gives (default {MIN_CONFIDENCE}; higher: more uncertain "
                         "verdicts, fewer false alarms)")
    tr.add_argument("--quiet", action="store_true", help="no progress bars")

    ca = sub.command(cmd_calibrate, "propose gradient thresholds from success trials: a "
                     "calibrated copy of the task file and a slope histogram")
    input_args(ca, "trials", "calibrate on the success trials this file labels")
    task_arg(ca)
    output_arg(ca, "calibrated task file to write (.yaml)")
    ca.add_argument("--plot", metavar="PNG", help="slope histograms with the thresholds "
                    "(default: the output's name with .png)")
    ca.add_argument("--rule", choices=RULES, default="shares",
                    help="'shares' (default): each threshold at the |slope| quantile that "
                         "keeps its label class's share in the HIRO profile; 'scale': the HIRO "
                         "ladder 70:46:23:1 times one factor per axis")
    ca.add_argument("--outcome", choices=("success", "failure"),
                    help="outcome of every trial given (overrides the dataset names)")
    ca.add_argument("--force", action="store_true", help="overwrite existing output files")

    pr = sub.command(cmd_predict, "verdicts per checkpoint for trials or datasets")
    input_args(pr, "paths", "predict the trials this file names (outcomes not needed)")
    model_arg(pr)
    task_arg(pr)
    pr.add_argument("--json", action="store_true", help="JSON lines instead of a table")
    pr.add_argument("--outcome", choices=("success", "failure"), help=argparse.SUPPRESS)

    ev = sub.command(cmd_evaluate, "evaluate the classifier (thesis protocol, repeated CV), "
                     "or score a trained bundle (--model)")
    input_args(ev, "datasets", "evaluate on exactly the trials this file labels")
    mode = ev.add_mutually_exclusive_group()
    # default None, not "cv": argparse takes an explicit "--protocol cv" for its default
    mode.add_argument("--protocol", choices=("thesis", "cv", "all", "anytime", "session",
                                              "boundary", "operator"),
                      help="'anytime': alarms inside a state (prefix model + contact-gated, "
                           "per-state policy), detection delay and false-alarm rate by "
                           "repeated CV (HIRO datasets: SIM and REAL apart; other inputs: one "
                           "domain; 2 success and 2 failure trials at least); "
                           "'session': leave one recording session out; 'boundary': the "
                           "failures by deviation magnitude and the calibration of "
                           "p_failure; 'operator': cv's latched-alarm figures, session and "
                           "boundary (default: cv)")
    mode.add_argument("--model", metavar="MODEL",
                      help="score this trained bundle ('default': the shipped one) instead of "
                           "training; the trials are encoded with the bundle's profile, and "
                           "--profile, --seed, --repeats, --repetitions, --no-search do not "
                           "apply")
    ev.add_argument("--out", help="output folder (created; required unless --model)")
    ev.add_argument("--outcome", choices=("success", "failure"),
                    help="with --model: outcome of every trial given (overrides the dataset "
                         "names)")
    profile_arg(ev)
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--repeats", type=int, default=10, help="CV repeats (default 10)")
    ev.add_argument("--repetitions", type=int, default=100,
                    help="thesis-protocol repetitions (default 100)")
    ev.add_argument("--no-search", action="store_true", help="no inner-CV search (faster)")
    ev.add_argument("--eval-period", type=float, default=0.1,
                    help="--protocol anytime: the evaluation grid's period in s, for training "
                         "and scoring (default 0.1, the nodes')")
    ev.add_argument("--quiet", action="store_true", help="no progress bars")

    rp = sub.command(cmd_replay, "replay trials through the ROS 2 node graph")
    rp.add_argument("trials", nargs="+", help="trial folders or rosbag2 bags")
    model_arg(rp)
    task_arg(rp)
    rp.add_argument("--json", action="store_true", help="JSON lines (rcbht predict schema + "
                    "latency_ms, complete, flags; see docs/messages.md)")
    rp.add_argument("--rate", type=float, default=3.0,
                    help="real-time factor (default 3: every node shares this process)")
    rp.add_argument("--domain", type=int, help="ROS domain id (default: private, 100-199)")

    lb = sub.command(cmd_labels,
                     "write a LABELS.csv template listing every trial found", profile=None)
    lb.add_argument("paths", nargs="+", metavar="PATH", help=inputs_help)
    output_arg(lb, "labels file to create (.csv)")
    task_arg(lb)
    topic_args(lb)

    rc = sub.command(cmd_record, "record trials from ROS 2 topics: a bag per trial, LABELS.csv")
    rc.add_argument("folder", help="folder of the bags and LABELS.csv (created; a new "
                    "session may reuse one: nothing is overwritten)")
    task_arg(rc)
    rc.add_argument("--no-labels", action="store_true", help="ignore rcbht/label")

    cv = sub.command(cmd_convert, "write a trial as a rosbag2 MCAP bag")
    trial_args(cv)
    output_arg(cv, "bag folder to create")

    dt = sub.command(cmd_demo_task,
                     "write a synthetic task of your own kind: task file, bags, labels")
    dt.add_argument("folder", help="folder to create (or an empty one)")
    dt.add_argument("--trials", type=int, default=12, help="trials per session (default 12)")
    dt.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    _warn.verbose = args.verbose
    try:
        return args.func(args)
    except BrokenPipeError:  # e.g. `rcbht predict ... | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (FileNotFoundError, ValueError, OSError) as exc:
        print(f"rcbht {args.command}: error: {exc}", file=sys.stderr)
        return 2
    finally:
        _warn.flush()


if __name__ == "__main__":
    sys.exit(main())
