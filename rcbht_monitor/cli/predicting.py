"""``rcbht predict`` and ``replay``: verdicts offline and through the node graph."""

from __future__ import annotations

import argparse

from rcbht_monitor.cli.common import _inputs, _model_config, _print_verdict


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
