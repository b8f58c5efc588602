"""A sensor slower than the HIRO task's period: a user with a 100 Hz sensor
copies config/tasks/hiro_snap.yaml with ``sample_period: 0.01`` and trains on their own
trials. Here their trials are the dev trials as a 100 Hz sensor records them
(:func:`rcbht_monitor.io.synthetic.at_rate`, with its per-sample noise of 0.02 N /
0.002 N·m), encoded with that 10 ms task; the baseline is the same trials at 200 Hz with the
5 ms task, as recorded and with the same noise added. All get the same out-of-fold
figures: repeated stratified 5-fold CV of the checkpoint classifiers (balanced accuracy at
the first state's checkpoint, "early", and at the trial's end, "late", as ``rcbht evaluate
--protocol cv``) and the operator's latched alarm from checkpoint verdicts (false alarms on
successes, failures alarmed; no anytime model), as ``rcbht evaluate``'s operator part.

    python benchmarks/slow_sensor.py [DATA] [--domain SIM] [--failures 30] [--repeats 3]
                                     [--no-search] [--quick]

DATA: the HIRO dev data (default ../shared/data/hiro_snap). Trials: every success of the
``--domain`` (SIM by default, or REAL) and ``--failures`` of its failures spread over the
sorted folders (0: all). ``--quick``: 8 + 8 trials, one
repeat, no hyper-parameter search (a smoke run, not a figure). The 10 ms task file is
written to a temporary folder, not shipped."""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.rates import pick  # noqa: E402
from rcbht_monitor.evaluation import operator as op  # noqa: E402
from rcbht_monitor.evaluation import protocols as ev  # noqa: E402
from rcbht_monitor.features.checkpoints import EncodedTrial  # noqa: E402
from rcbht_monitor.io.synthetic import at_rate  # noqa: E402
from rcbht_monitor.io.trials import Trial, load_trial  # noqa: E402
from rcbht_monitor.learn.training import default_specs  # noqa: E402
from rcbht_monitor.taxonomy.config import TaxonomyConfig, load_config  # noqa: E402

TASK = ROOT / "config" / "tasks" / "hiro_snap.yaml"
SLOW_RATE = 100.0  # Hz, ros2_controllers' default update_rate


def task_file(period: float, folder: Path) -> Path:
    """A copy of the HIRO task file with ``sample_period: period`` (and its own name)."""
    text = TASK.read_text()
    if "\nsample_period: 0.005\n" not in text:
        raise RuntimeError(f"{TASK} has no line 'sample_period: 0.005' to change")
    text = text.replace("\nsample_period: 0.005\n", f"\nsample_period: {period:g}\n")
    text = text.replace("\nname: hiro_snap\n", f"\nname: hiro_snap_{period * 1e3:g}ms\n")
    path = folder / f"hiro_snap_{period * 1e3:g}ms.yaml"
    path.write_text(text)
    return path


def dev_trials(data: Path, domain: str, successes: int, failures: int) -> list[Trial]:
    """The successes (0: all) and failures (0: all) of a domain of the dev data (SIM or
    REAL), spread over their sorted folders."""
    folders = (pick(data / f"{domain}_HIRO_ONE_SA_SUCCESS", successes)
               + pick(data / f"{domain}_HIRO_ONE_SA_ERROR_CHARAC", failures))
    return [load_trial(f) for f in folders]


def figures(encoded: list[EncodedTrial], cfg: TaxonomyConfig, repeats: int,
            search: bool) -> dict[str, float]:
    """Out-of-fold balanced accuracy early and late (mean, worst repeat), false alarms and
    failures alarmed (mean, worst repeat)."""
    specs = default_specs((*cfg.task.states, "end"))
    out: dict[str, float] = {}
    for name, cp in (("early", cfg.task.states[0]), ("late", "end")):
        t = ev.task(encoded, cp, specs[cp], name)
        s = ev.summarise(ev.repeated_cv(t, ev.svm_factory(search), repeats))
        out[f"{name} balanced"] = s["balanced_accuracy"]["mean"]
        out[f"{name} worst"] = s["balanced_accuracy"]["worst"]
    res = op.operator_cv(encoded, None, cfg, repeats, search=search)
    summary = next(iter(res["domains"].values()))["summary"]
    for key in ("false_alarm_rate", "alarmed_share"):
        out[key] = summary[key]["mean"]
        out[f"{key} worst"] = summary[key]["worst"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", nargs="?", default=str(ROOT.parent / "shared/data/hiro_snap"))
    ap.add_argument("--domain", choices=("SIM", "REAL"), default="SIM")
    ap.add_argument("--successes", type=int, default=0, help="successes, spread (0: all)")
    ap.add_argument("--failures", type=int, default=30, help="failures, spread (0: all)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-search", action="store_true", help="no hyper-parameter search")
    ap.add_argument("--quick", action="store_true", help="8 + 8 trials, 1 repeat, no search")
    args = ap.parse_args(argv)
    if args.quick:
        args.successes, args.failures, args.repeats, args.no_search = 8, 8, 1, True

    t0 = time.perf_counter()
    trials = dev_trials(Path(args.data), args.domain, args.successes, args.failures)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, period, rate in (("200 Hz, 5 ms task", 0.005, None),
                                    ("200 Hz noisy, 5 ms", 0.005, 200.0),
                                    (f"{SLOW_RATE:g} Hz noisy, 10 ms", 0.01, SLOW_RATE)):
            cfg = load_config(task=task_file(period, Path(tmp)))
            encoded = [EncodedTrial.of(at_rate(tr, rate, seed=k) if rate else tr, cfg)
                       for k, tr in enumerate(trials)]
            rows[label] = figures(encoded, cfg, args.repeats, not args.no_search)
    n_fail = sum(tr.outcome == "failure" for tr in trials)
    print(f"{len(trials)} {args.domain} trials ({len(trials) - n_fail} successes, "
          f"{n_fail} failures), "
          f"{args.repeats} repeat(s) of stratified 5-fold CV, search "
          f"{'off' if args.no_search else 'on'}, {time.perf_counter() - t0:.0f} s")
    print("noisy: the dev trials interpolated to the rate, noise 0.02 N / 0.002 N·m per sample")
    print(f"{'input, task':<22} {'early bal. %':>13} {'late bal. %':>12} "
          f"{'false alarms %':>15} {'failures alarmed %':>19}   (mean, worst repeat)")
    for label, f in rows.items():
        print(f"{label:<22} "
              f"{100 * f['early balanced']:>6.1f} ({100 * f['early worst']:>4.1f}) "
              f"{100 * f['late balanced']:>5.1f} ({100 * f['late worst']:>4.1f}) "
              f"{100 * f['false_alarm_rate']:>8.1f} ({100 * f['false_alarm_rate worst']:>4.1f}) "
              f"{100 * f['alarmed_share']:>12.1f} ({100 * f['alarmed_share worst']:>4.1f})")
    ok = all(np.isfinite(v) for f in rows.values() for v in f.values())
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
