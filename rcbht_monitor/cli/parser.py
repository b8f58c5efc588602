"""The ``rcbht`` argument parser: every command and option (the commands live beside it)."""

from __future__ import annotations

import argparse
import inspect

from rcbht_monitor import __version__
from rcbht_monitor.cli.encoding import cmd_convert, cmd_encode, cmd_plot
from rcbht_monitor.cli.evaluating import cmd_evaluate
from rcbht_monitor.cli.live import cmd_label, cmd_set_model, cmd_watch
from rcbht_monitor.cli.predicting import cmd_predict, cmd_replay
from rcbht_monitor.cli.recording import cmd_demo_task, cmd_labels, cmd_record
from rcbht_monitor.cli.training import cmd_calibrate, cmd_train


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
    from rcbht_monitor.evaluation.calibration_check import FOLDS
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
    from rcbht_monitor.taxonomy.calibration import DEFAULT_RULE, RULES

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
        sp.add_argument("trial", help="one trial: a HIRO trial folder, a rosbag2 bag holding "
                        "one trial (a bag folder or its .mcap / .db3 file), or <bag>#<n>: the "
                        "bag's n-th trial (by the task's states; rcbht labels BAG lists them)")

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

    def namespace_arg(sp):
        sp.add_argument("--namespace", default="", metavar="NS", help="the cell's ROS "
                        "namespace: where its nodes run (launch namespace:=NS); rcbht/* topics "
                        "and node names resolve in it (default: the root)")

    def profile_arg(sp):
        task_arg(sp)
        sp.add_argument("--profile", help="gradient-threshold profile of the task (hiro_snap: "
                        "'reference' reproduces the original, moment scale chosen from the "
                        "whole trial; 'online' is causal; default: the task's default_profile, "
                        "online for hiro_snap)")

    e = sub.command(cmd_encode, "encode a trial into the taxonomy layers")
    trial_args(e)
    topic_args(e)
    e.add_argument("--format", choices=("reference", "json"), default="reference",
                   help="'reference': the original tool's Segments/Composites/llBehaviors/"
                        "hlBehaviors text files (diff them against it; with --profile "
                        "reference they are the original's); 'json': one "
                        "encoding.json, schema rcbht.encoding/1 (rcbht_monitor/io/serialize.py)")
    e.add_argument("--out", required=True, help="output folder (created)")
    profile_arg(e)

    pl = sub.command(cmd_plot, "draw the layers of a trial (thesis Fig. A.5 view)")
    trial_args(pl)
    topic_args(pl)
    output_arg(pl, "PNG file to write")
    model_arg(pl, "model bundle whose verdicts to show (default: the shipped one, when "
                  "--task is its task)")
    pl.add_argument("--labels", metavar="LABELS.csv", help="a labels file labelling the "
                    "trial: its outcome in the title (default: from a HIRO dataset name)")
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
    input_args(ca, "trials", "calibrate on the success trials this file labels (the check "
               "uses its failures too)")
    profile_arg(ca)
    output_arg(ca, "calibrated task file to write (.yaml)")
    ca.add_argument("--plot", metavar="PNG", help="slope histograms with the thresholds "
                    "(default: the output's name with .png)")
    ca.add_argument("--rule", choices=RULES, default=DEFAULT_RULE,
                    help="'scale' (default): the HIRO ladder 70:46:23:1 times one factor per "
                         "axis; 'shares': each threshold at the |slope| quantile that keeps its "
                         "label class's share of the time in the HIRO profile")
    ca.add_argument("--folds", type=int, default=FOLDS,
                    help=f"folds of the check's CV by trial (default {FOLDS})")
    ca.add_argument("--no-check", action="store_true",
                    help="do not compare the proposal with the given thresholds out of fold")
    ca.add_argument("--augment-noise", type=int, default=0, metavar="K",
                    help="the check's classifiers train as `rcbht train --augment-noise K` "
                         "does (default 0: no noisy copies)")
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
    rp.add_argument("trials", nargs="+", metavar="PATH", help=inputs_help + "; <bag>#<n>: "
                    "the bag's n-th trial only")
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

    la = sub.command(cmd_label, "label the last recorded trial live (rcbht/label)",
                     profile=None)
    la.add_argument("label", metavar="LABEL", help="success, failure or failure:CLASS")
    la.add_argument("--trial", metavar="NAME", help="the recorded trial to label (its "
                    "LABELS.csv row, e.g. trial-20260101-120000-000; default: the last that "
                    "ended)")
    la.add_argument("--timeout", type=float, default=10.0, metavar="S", help="s to wait for "
                    "the recorder and its answer (default 10)")
    namespace_arg(la)

    sm = sub.command(cmd_set_model, "swap the running monitor's model bundle (its model "
                     "parameter)", profile=None)
    sm.add_argument("model", metavar="MODEL", help="bundle file (.npz), or 'default': the "
                    "shipped one")
    sm.add_argument("--node", default="failure_monitor", help="the monitor node (default "
                    "failure_monitor, in --namespace; or absolute: /NS/failure_monitor)")
    sm.add_argument("--timeout", type=float, default=10.0, metavar="S", help="s to wait for "
                    "the node and its answer (default 10)")
    namespace_arg(sm)

    wa = sub.command(cmd_watch, "print the running cell's verdicts, alarm, recorded trials, "
                     "labels and model swaps", profile=None)
    namespace_arg(wa)

    cv = sub.command(cmd_convert, "write a trial as a rosbag2 MCAP bag", profile=None)
    trial_args(cv)
    output_arg(cv, "bag folder to create")
    task_arg(cv)

    dt = sub.command(cmd_demo_task,
                     "write a synthetic task of your own kind: task file, bags, labels")
    dt.add_argument("folder", help="folder to create (or an empty one)")
    dt.add_argument("--trials", type=int, default=12, help="trials per session (default 12)")
    dt.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    return p
