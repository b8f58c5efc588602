"""``rcbht label``, ``set-model`` and ``watch``: the operator's side of a running cell,
without the ``ros2`` CLI."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path


def _error(command: str, exc: Exception) -> int:
    print(f"rcbht {command}: error: {exc}", file=sys.stderr)
    return 1


def cmd_label(args: argparse.Namespace) -> int:
    """Label a recorded trial live: publish LABEL (success, failure or failure:CLASS) on
    rcbht/label, as `ros2 topic pub --once rcbht/label std_msgs/msg/String "data: LABEL"`
    does, once the trial recorder (rcbht record) is matched, and print its answer. The label
    fills in the outcome of the last trial that ended (also while the next one runs), or
    with --trial NAME of that trial (a bag this recorder wrote: its LABELS.csv row), once.
    Exit 0 when taken; 1 when rejected, or no recorder answered (the message says whether
    the label was sent). On the ROS domain of ROS_DOMAIN_ID (default 0)."""
    from rcbht_monitor.io.recording import TRIAL_SEP, parse_label, split_label

    words, named = split_label(args.label)  # a LabelRejectedError (a ValueError): exit 2
    parse_label(words)  # refused here, before any node starts
    if named and args.trial:
        raise ValueError(f"{args.label!r} names its trial already; drop --trial")
    text = f"{words.strip()}{TRIAL_SEP}{args.trial.strip()}" if args.trial else \
        args.label.strip()
    from rcbht_monitor.nodes.live import send_label

    try:
        answers = send_label(text, args.timeout, args.namespace)
    except TimeoutError as exc:
        return _error("label", exc)
    for a in answers:
        print(f"{a.who}: {a.message}", file=sys.stdout if a.ok else sys.stderr)
    return 0 if all(a.ok for a in answers) else 1


def cmd_set_model(args: argparse.Namespace) -> int:
    """Swap the running monitor's model bundle: set the model parameter of the
    failure_monitor node to MODEL (an absolute path is sent; 'default': the shipped bundle)
    through its parameter services, as `ros2 param set failure_monitor model MODEL` does.
    The monitor loads and checks it at once: the trial running finishes on the old bundle,
    the next one uses the new (rcbht watch shows the swap and each verdict's model). Exit 0
    when taken; 1 when refused (the node's reason printed) or no node answered. On the ROS
    domain of ROS_DOMAIN_ID (default 0)."""
    path = "" if args.model == "default" else str(Path(args.model).resolve())
    if path and not Path(path).is_file():
        raise FileNotFoundError(f"model bundle not found: {path}")
    from rcbht_monitor.nodes.live import set_model

    try:
        answer = set_model(path, args.node, args.timeout, args.namespace)
    except TimeoutError as exc:
        return _error("set-model", exc)
    if not answer.ok:
        print(f"{answer.who}: refused: {answer.message}", file=sys.stderr)
        return 1
    print(f"{answer.who}: model {path or '(the shipped bundle)'} taken: it judges the trials "
          "that start from now on")
    return 0


def cmd_watch(args: argparse.Namespace) -> int:
    """Print the running cell until Ctrl-C: each verdict (level, trial, checkpoint, outcome,
    p_failure, decision, the bundle that judged it), the failure alarm, the trials the
    recorder writes, the labels it takes or rejects, the monitor's model swaps, and any other
    rcbht status worse than OK on /diagnostics. On the ROS domain of ROS_DOMAIN_ID (default
    0)."""
    from rcbht_monitor.nodes.live import watch

    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):  # a clean stop, also as a background job
        signal.signal(sig, lambda *_: stop.append(1))
    watch(lambda line: print(line, flush=True), stop=lambda: bool(stop),
          namespace=args.namespace)
    return 0
