"""The learning curve of a new team: trial-level figures of bundles
trained on 5 / 10 / 20 / all successes x 0 / 2 / 5 / 10 / 20 failures, >= 5 seeds, the
successes held out by recording session (:mod:`rcbht_monitor.evaluation.learning_curve`),
on the HIRO dev data (SIM: its two sessions of 13 and 16 successes held out in turn; REAL
has one session of successes, which cannot be held out by session) and on the synthetic
press_fit_demo task (``rcbht demo-task``'s trials, generated here in memory: two sessions
of 30 successes and 30 failures), and a first week (4 successes, 16 failures).
Prints a table per task and the learning-curve targets, met or not.

    python benchmarks/learning_curve.py [DATA] [--seeds 5] [--quick] [--cache FILE]
                                        [--sweep 0.01,0.02,0.05,0.1] [--out DIR] [--no-dev]
                                        [--no-synthetic]

DATA: the HIRO dev data (default ../shared/data/hiro_snap). ``--cache FILE``: the encoded dev
trials are kept there (a local pickle, not a bundle) for the next run. ``--sweep``: the
success-only trade-off, all successes trained for other false-alarm rates. ``--quick``: 2 seeds,
5 / 10 successes x 0 / 2 failures (no first-week cell), at most 40 test failures per cell, the
inner-CV search off (the test runs it). About 8 minutes on 2 cores in full, encoding
included."""

from __future__ import annotations

import argparse
import json
import pickle
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def dev_trials(data: str, cache: str | None) -> list:
    """The encoded dev trials (from ``cache`` when it holds them)."""
    from rcbht_monitor.features.checkpoints import encode_trials
    from rcbht_monitor.taxonomy import load_config

    if cache and Path(cache).is_file():
        return pickle.loads(Path(cache).read_bytes())
    enc = encode_trials([data], load_config("online"), report=lambda w: None, n_jobs=2,
                        progress=True)
    if cache:
        Path(cache).write_bytes(pickle.dumps(enc))
    return enc


def synthetic_trials(per_session: int = 24, sessions: int = 2):
    """The press_fit_demo task's config and encoded trials: ``sessions`` sessions of
    ``per_session`` trials (half successes), named as the trials of a bag
    (``session-<s>#<k>``)."""
    from rcbht_monitor.features.checkpoints import EncodedTrial
    from rcbht_monitor.io.synthetic import PRESS_FIT_TASK, press_fit_trial
    from rcbht_monitor.io.trials import Trial
    from rcbht_monitor.taxonomy import load_config
    from rcbht_monitor.taxonomy.task import default_task_path

    cfg = load_config(None, default_task_path().parent / f"{PRESS_FIT_TASK}.yaml")
    out = []
    for s in range(1, sessions + 1):
        for k in range(per_session):
            kind = ("success", "failure")[k % 2]
            t = press_fit_trial(kind, seed=1000 * s + k)
            t = Trial(f"session-{s}#{k + 1}", t.dataset, None, t.t, t.wrench,
                      t.state_entries, t.outcome, state_names=t.state_names)
            out.append(EncodedTrial.of(t, cfg))
    return cfg, out


def main(argv: list[str] | None = None) -> int:
    from rcbht_monitor.evaluation import learning_curve as lc
    from rcbht_monitor.taxonomy import load_config

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", nargs="?", default=str(ROOT.parent / "shared/data/hiro_snap"))
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--cache")
    ap.add_argument("--out", help="folder for learning_curve.json/.md and the plot")
    ap.add_argument("--no-dev", action="store_true")
    ap.add_argument("--no-synthetic", action="store_true")
    ap.add_argument("--sweep", type=lambda v: [float(x) for x in v.split(",")],
                    default=[0.01, 0.02, 0.05, 0.1], help="success-only bundles of all successes "
                    "trained for these --target-false-alarm rates (comma-separated; default "
                    "0.01,0.02,0.05,0.1; empty with --quick)")
    args = ap.parse_args(argv)
    grid = dict(successes=(5, 10), failures=(0, 2), seeds=range(2), search=False,
                max_test_failures=40) if args.quick else \
        dict(successes=lc.SUCCESSES, failures=lc.FAILURES, seeds=range(args.seeds),
             extra=lc.EXTRA_CELLS)
    if args.quick:
        args.sweep = []
    results, lines = {}, []
    tasks = []
    if not args.no_dev and Path(args.data).is_dir():
        enc = dev_trials(args.data, args.cache)
        sim = [f for f in lc.success_folds(enc) if f.startswith("SIM")]
        tasks.append(("HIRO dev data (SIM)", load_config("online"), enc, sim))
    elif not args.no_dev:
        print(f"no dev data at {args.data}: the synthetic task only", file=sys.stderr)
    if not args.no_synthetic:
        cfg, enc = synthetic_trials(12 if args.quick else 60)
        tasks.append(("synthetic press_fit_demo", cfg, enc, None))
    for title, cfg, enc, folds in tasks:
        print(f"== {title}", flush=True)
        res = lc.learning_curve(enc, cfg, folds=folds, progress=lambda s: print("  " + s,
                                                                               flush=True),
                                **grid)
        results[title] = res
        lines += lc.table(res, title) + [""] + lc.targets(res) + [""]
        if args.sweep:
            sweep = lc.target_sweep(enc, cfg, args.sweep, seeds=grid["seeds"], folds=folds,
                                    progress=lambda s: print("  " + s, flush=True))
            res["target_sweep"] = sweep
            lines += [f"success-only, all successes, by target ({title}):", "",
                      *lc.sweep_table(sweep), ""]
    print("\n".join(lines))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "learning_curve.json").write_text(json.dumps(results, indent=1) + "\n")
        (out / "learning_curve.md").write_text("\n".join(lines) + "\n")
        from rcbht_monitor.viz.learning_curve import plot_learning_curve
        print(f"wrote {plot_learning_curve(results, out / 'learning_curve.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
