"""``rcbht train`` and ``calibrate``: a model bundle, a calibrated task file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rcbht_monitor.cli.common import _check_classes, _config, _inputs, _warn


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
    raw-segment slopes (independent of the thresholds) give each axis's thresholds by --rule
    (scale: the HIRO ladder times one factor per axis; shares: each label class keeps its
    share of the time in the HIRO profile; shares of time, so that sensor noise does not pull
    them down), and the trials' peak contact deviation gives contact_force. Then checks it:
    with labelled successes and failures, the model trained on the proposal, on the given
    task's thresholds and on the proposal x0.5 and x2 are compared out of fold (--folds-fold
    CV by trial; --augment-noise as rcbht train's) on false alarms, failures alarmed,
    uncertain share and balanced accuracy, paired trial by trial (a sign test); the table is
    printed and written into the file, and the best is recommended. Writes a copy
    of the task file with the proposal (or the recommended scaling of it) as its default
    profile 'calibrated' (the other profiles unchanged) and a PNG of the slope histograms
    with the thresholds (docs/tasks.md, "Calibrating the thresholds"). The task's profile
    (--profile, default its default_profile) is the given thresholds, and its noise_floor, if
    any, is kept (the sensor's)."""
    from rcbht_monitor.evaluation.calibration_check import (
        GIVEN,
        PROPOSAL,
        CheckError,
        best,
        check,
        factor_of,
        table,
    )
    from rcbht_monitor.features.calibration import (
        calibrate_trials,
        describe,
        pooled,
        rescaled,
        success_trials,
    )
    from rcbht_monitor.io.labels import read_labels
    from rcbht_monitor.io.sources import find_inputs, nothing_found
    from rcbht_monitor.learn.augment import NoiseAugment
    from rcbht_monitor.taxonomy import load_config
    from rcbht_monitor.taxonomy.calibration import write_calibrated_task
    from rcbht_monitor.viz.calibration import plot_slopes

    cfg = load_config(args.profile, args.task)
    out = Path(args.output)
    png = Path(args.plot) if args.plot else out.with_suffix(".png")
    for path in (out, png):
        if path.exists() and not args.force:
            raise FileExistsError(f"{path} exists; give another name or --force")
    if not args.trials and not args.labels:
        raise ValueError("give trial folders, datasets or bags, or --labels LABELS.csv")
    if args.folds < 2:
        raise ValueError(f"--folds must be 2 or more, got {args.folds}")
    refs = find_inputs(args.trials, cfg.task, read_labels(args.labels) if args.labels else None,
                       args.wrench_topic, args.state_topic, _warn)
    if not refs:
        raise ValueError(nothing_found(args.trials))
    trials = [r.load(cfg.task, args.outcome) for r in refs]
    used = success_trials(trials, cfg)
    for w in (w for t in used for w in t.warnings):
        _warn(w)
    cal, measures = calibrate_trials(used, cfg, args.rule)
    source = Path(cfg.task.path).name
    ref = cfg.profile.thresholds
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
    if cal.noise_floor:
        print("  noise_floor (the sensor's, kept as given) "
              + " ".join(f"{ax} {v:.3g}" for ax, v in cal.noise_floor.items()))
    notes = ["not checked (--no-check)"]
    if not args.no_check:
        try:
            rows = check(trials, cfg, cal, args.folds, progress=lambda name: print(
                f"  ... checking {name}", file=sys.stderr, flush=True),
                augment=NoiseAugment(args.augment_noise), n_jobs=2)
        except CheckError as e:
            notes = [f"not checked: {e}"]
        else:
            notes = table(rows, args.folds, f"profile {cfg.profile.name!r} of {source}")
            top = best(rows).name
            if top == GIVEN:
                notes.append(f"written: the proposal; keep training with {source}")
            elif top != PROPOSAL:
                cal = rescaled(cal, measures, factor_of(top), cfg.axes)
                notes.append(f"written: the {top} thresholds")
    for line in notes:
        print(line)
    write_calibrated_task(out, cfg.task, cal, source, describe(measures), notes)
    slopes, durations = pooled(measures, cfg.axes)
    plot_slopes(slopes, cal, png, ref, f"{cfg.task.name}: rule '{cal.rule}', "
                f"{describe(measures)}", durations)
    print(f"wrote {out} (default profile 'calibrated') and {png}")
    return 0
