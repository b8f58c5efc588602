"""``rcbht encode``, ``plot`` and ``convert``: one trial's layers, figure or bag."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rcbht_monitor.cli.common import _config, _load


def cmd_encode(args: argparse.Namespace) -> int:
    """Encode one trial (a trial folder with R_Torques.dat + R_State.dat, a bag of one trial,
    or BAG#n: the bag's n-th trial), at the task's sample period, into primitives, motion
    composites, low- and high-level behaviours."""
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
    """Draw one trial (a trial folder, a bag of one trial, or BAG#n) at the task's sample
    period: one panel per axis with the wrench, primitive line fits, MC labels above, LLB
    labels below, the states by name; per state the model's verdict (outcome and p_failure)
    at its end, the end verdict, and the anytime alarm's time (a dashed line) if one fires.
    The model: --model (refused unless trained for --task), else the shipped bundle when
    the task is its task (else no verdicts: said in the figure)."""
    from rcbht_monitor.viz.trial import plot_trial

    cfg = _config(args)
    trial = _load(args)
    bundle, why = _plot_bundle(args, cfg.task)
    if why:
        print(f"note: {why}", file=sys.stderr)
    path = plot_trial(trial, args.output, bundle=bundle, config=cfg, note=why)
    print(f"{trial.id}: wrote {path}")
    return 0


def _plot_bundle(args: argparse.Namespace, task):
    """The bundle whose verdicts ``rcbht plot`` draws, and why there is none (or "")."""
    from rcbht_monitor.learn.bundle import load_bundle

    if args.model:
        return load_bundle(args.model, args.task), ""
    shipped = load_bundle(None)
    if task.differences(shipped.config.task.identity()):
        return None, (f"no verdicts: the shipped model is of task {shipped.config.task.name!r},"
                      f" not {task.name!r} (give --model MODEL trained for it)")
    return shipped, ""


def cmd_convert(args: argparse.Namespace) -> int:
    """Write one trial (a trial folder, a bag of one trial, or BAG#n) as a rosbag2 bag
    (MCAP) with the task's wrench (WrenchStamped) and state (String) topics (/wrench and
    /controller_state for the default task) and /rcbht/trial, which `ros2 bag play`, the
    wrench player and every command read back with the same --task."""
    from rcbht_monitor.io.loading import bag_topic, convert

    task = _config(args).task
    out = convert(args.trial, args.output, task)
    print(f"wrote {out} (topics {bag_topic(task, 'wrench')}, {bag_topic(task, 'state')}, "
          "/rcbht/trial; MCAP)")
    return 0
