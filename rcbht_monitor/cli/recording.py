"""``rcbht labels``, ``record`` and ``demo-task``: a labels template, trials recorded beside
the robot, a synthetic task."""

from __future__ import annotations

import argparse
from pathlib import Path

from rcbht_monitor.cli.common import _config, _warn


def cmd_labels(args: argparse.Namespace) -> int:
    """List every trial found under the paths (a bag's trials as <bag>#<n>) in a new labels file,
    with paths relative to it and the outcome empty -- except where the name gives it (HIRO
    datasets *_SUCCESS* / *_ERROR*, and then a SIM failure's deviation pattern as
    failure_class). Fill in success or failure, then train with --labels. Never overwrites
    a file."""
    from rcbht_monitor.io.labels import write_labels
    from rcbht_monitor.io.sources import find_inputs, nothing_found, template_rows

    out = Path(args.output)
    if out.exists():  # before reading every bag
        raise FileExistsError(f"{out} exists; give a new file name (a labels file is never "
                              "overwritten)")
    refs = find_inputs(args.paths, _config(args).task, None, args.wrench_topic,
                       args.state_topic, _warn)
    if not refs:
        raise ValueError(nothing_found(args.paths))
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
