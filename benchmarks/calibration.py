"""Validation of ``rcbht calibrate`` on the HIRO dev trials, where the
answer is known: the published thresholds, and forces scaled by a known factor.

    python benchmarks/calibration.py [DATA] [--rule shares|scale] [--repeats 5]
                                     [--scales 10 0.1] [--splits 5] [--no-cv] [--shares]
                                     [--max-iterations 8]

Printed:

1. the thresholds calibrated on all dev successes, as ratios to the published ``online``
   ones (the rule's HIRO shares come from these trials: this checks the implementation);
2. held out: shares measured on a random half of the successes (per dataset), thresholds
   calibrated on the other half (``--splits`` halvings): the ratio range per axis;
3. calibrated on the SIM or the REAL successes alone (the trial mix matters);
4. every trial's forces and moments times each ``--scales`` factor: the calibrated thresholds
   over factor x published, the raw-segment count against the unscaled trials, and the
   contact force over factor x 2 N;
5. (unless ``--no-cv``) repeated stratified 5-fold CV (``evaluation.protocols.repeated_cv``,
   the same folds for every threshold set: same trials, order and seeds) of every checkpoint
   per domain: balanced accuracy with the published thresholds, with the calibrated ones,
   and on the scaled trials with their calibrated thresholds and with the published ones.

``--hidden`` runs instead the case of a sensor this project has not seen: every trial (or
``--trials N`` per class, drawn with ``--seed``), each axis scaled by its own factor drawn
log-uniform in [0.1, 10] with ``--seed`` (forces and moments apart), as a ``--rates`` sensor
records it (``io.synthetic.at_rate``: interpolated, gaussian noise of FORCE_NOISE /
MOMENT_NOISE per sample; ``--noise relative``: the noise scaled with its axis). Printed per
rate: the calibrated thresholds over the true ones (factor x published; target within 15 %),
and the check of ``rcbht calibrate`` (``evaluation.calibration_check``, ``--folds``; its
classifiers as ``rcbht train --augment-noise K`` with ``--augment-noise``): the uncalibrated
and the calibrated model out of fold on the operator's figures (target: calibrated at least
as good on every figure).

``--shares`` prints only the constants of the rule (``HIRO_SHARES``, ``HIRO_CONTACT_SHARE``)
as measured on DATA. About 2 min per threshold set and 5 CV repeats on 2 cores.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from rcbht_monitor.evaluation.calibration_check import FOLDS
from rcbht_monitor.evaluation.protocols import _specs, repeated_cv, svm_factory, task
from rcbht_monitor.features.calibration import (
    MAX_ITERATIONS,
    TrialMeasures,
    calibrate_trials,
    describe,
    measure,
    pooled,
    success_trials,
)
from rcbht_monitor.features.checkpoints import EncodedTrial
from rcbht_monitor.features.labels import domain_of
from rcbht_monitor.features.prefix import CONTACT_N
from rcbht_monitor.io.sources import find_inputs
from rcbht_monitor.io.synthetic import at_rate
from rcbht_monitor.io.trials import Trial
from rcbht_monitor.learn.augment import NoiseAugment
from rcbht_monitor.taxonomy.calibration import (
    DEFAULT_RULE,
    RULES,
    Calibration,
    calibrate,
    calibrated_config,
    exceedance,
)
from rcbht_monitor.taxonomy.config import TaxonomyConfig, load_config

ROOT = Path(__file__).resolve().parents[1]


def load(data: str, cfg: TaxonomyConfig) -> list[Trial]:
    """Every trial under ``data`` (HIRO folders), with the outcome of its dataset name."""
    return [r.load(cfg.task) for r in find_inputs([data], cfg.task, report=lambda w: None)]


def scaled(trials: Sequence[Trial], factor: float) -> list[Trial]:
    """The trials with forces and moments times ``factor``."""
    return [replace(t, wrench=t.wrench * factor) for t in trials]


def run_calibration(measures: Sequence[TrialMeasures], cfg: TaxonomyConfig, rule: str,
                    shares: dict | None = None) -> Calibration:
    slopes, durations = pooled(measures, cfg.axes)
    return calibrate(slopes, rule, shares, contact_peaks=[m.contact_peak for m in measures],
                     durations=durations)


def published(cfg: TaxonomyConfig) -> dict[str, np.ndarray]:
    return {ax: np.asarray(cfg.profile.thresholds[ax], float) for ax in cfg.axes}


def ratio_line(cal: Calibration, ref: dict[str, np.ndarray], factor: float = 1.0) -> str:
    return "  ".join(f"{ax} " + " ".join(f"{r:.2f}" for r in cal.ratios(
        {a: factor * v for a, v in ref.items()})[ax]) for ax in cal.thresholds)


def held_out(measures: Sequence[TrialMeasures], cfg: TaxonomyConfig, rule: str, splits: int,
             seed: int = 0) -> dict[str, tuple[float, float]]:
    """Per axis, the range of calibrated / published over ``splits`` halvings (shares from
    one half of each dataset's successes, thresholds from the other)."""
    ref, rng = published(cfg), np.random.default_rng(seed)
    lo = {ax: np.inf for ax in cfg.axes}
    hi = {ax: -np.inf for ax in cfg.axes}
    by_set: dict[str, list[TrialMeasures]] = {}
    for m in measures:
        by_set.setdefault(m.dataset, []).append(m)
    for _ in range(splits):
        a, b = [], []
        for items in by_set.values():
            order = rng.permutation(len(items))
            half = len(items) // 2
            a += [items[i] for i in order[:half]]
            b += [items[i] for i in order[half:]]
        pa, da = pooled(a, cfg.axes)
        shares = {ax: tuple(exceedance(pa[ax], ref[ax], da[ax])) for ax in cfg.axes}
        r = run_calibration(b, cfg, rule, shares).ratios(ref)
        for ax in cfg.axes:
            lo[ax], hi[ax] = min(lo[ax], r[ax].min()), max(hi[ax], r[ax].max())
    return {ax: (lo[ax], hi[ax]) for ax in cfg.axes}


def _encode(trial: Trial, cfg: TaxonomyConfig) -> EncodedTrial:
    return EncodedTrial.of(trial, cfg)


def encode(trials: Sequence[Trial], cfg: TaxonomyConfig, jobs: int) -> list[EncodedTrial]:
    import joblib

    return list(joblib.Parallel(n_jobs=jobs)(joblib.delayed(_encode)(t, cfg) for t in trials))


def cv_scores(encoded: Sequence[EncodedTrial], repeats: int, seed: int = 0
              ) -> dict[tuple[str, str], tuple[float, float]]:
    """Mean and sd over repetitions of the balanced accuracy per (domain, checkpoint)."""
    domains: dict[str, list[EncodedTrial]] = {}
    for e in encoded:
        domains.setdefault(domain_of(e.trial.dataset), []).append(e)
    if len(domains) > 1:
        domains["+".join(sorted(domains))] = list(encoded)
    out = {}
    specs = _specs(list(encoded))
    for dom, items in sorted(domains.items()):
        for cp, spec in specs.items():
            t = task(items, cp, spec, f"{dom} {cp}")
            if len(t.y) == 0 or np.bincount(t.y, minlength=2).min() < 2:
                continue
            bal = [r["balanced_accuracy"] for r in repeated_cv(t, svm_factory(True), repeats,
                                                               seed=seed)]
            out[(dom, cp)] = (float(np.mean(bal)), float(np.std(bal)))
    return out


def print_shares(measures: Sequence[TrialMeasures], cfg: TaxonomyConfig) -> None:
    ref, (slopes, dur) = published(cfg), pooled(measures, cfg.axes)
    print(f"HIRO_SHARES ({describe(measures)}, profile {cfg.profile.name!r}; shares of time):")
    for ax in cfg.axes:
        c = exceedance(slopes[ax], ref[ax], dur[ax])
        print(f'    "{ax}": ({", ".join(f"{v:.4g}" for v in c)}),')
    peak = float(np.median([m.contact_peak for m in measures]))
    print(f"HIRO_CONTACT_SHARE = {CONTACT_N / peak:.4g}  # {CONTACT_N} N / median peak "
          f"{peak:.4g} N")


def axis_scales(seed: int, axes: Sequence[str]) -> np.ndarray:
    """One factor per axis, log-uniform in [0.1, 10] (seeded)."""
    return 10.0 ** np.random.default_rng(seed).uniform(-1.0, 1.0, len(axes))


def sensor(trials: Sequence[Trial], rate: float, scales: np.ndarray,
           noise: str = "absolute") -> list[Trial]:
    """The trials, each axis times its scale, as a ``rate`` Hz sensor with noise records
    them: ``absolute``, the noise of ``at_rate`` whatever the scale; ``relative``, scaled with
    its axis (the HIRO signal-to-noise ratio on every axis)."""
    if noise == "absolute":
        return [replace(at_rate(replace(t, wrench=t.wrench * scales), rate, seed=k),
                        name=t.name) for k, t in enumerate(trials)]
    return [replace(z, name=t.name, wrench=z.wrench * scales)
            for k, t in enumerate(trials) for z in [at_rate(t, rate, seed=k)]]


def subset(trials: Sequence[Trial], n: int, seed: int) -> list[Trial]:
    """``n`` trials of each outcome (all when ``n`` is 0 or more than there are)."""
    rng, out = np.random.default_rng(seed), []
    for kind in ("success", "failure"):
        items = [t for t in trials if t.outcome == kind]
        pick = sorted(rng.choice(len(items), min(n, len(items)), replace=False)) if n else \
            range(len(items))
        out += [items[i] for i in pick]
    return out


def hidden(trials: Sequence[Trial], cfg: TaxonomyConfig, args: argparse.Namespace) -> bool:
    """The hidden-like case (module doc); True when every target is met."""
    from rcbht_monitor.evaluation.calibration_check import (
        GIVEN,
        PROPOSAL,
        check,
        compare,
        table,
    )

    scales = axis_scales(args.seed, cfg.axes)
    used = subset(trials, args.trials, args.seed)
    ref, ok = published(cfg), True
    print(f"hidden-like sensor: {len(used)} trials, {args.noise} noise; axis scales "
          + " ".join(f"{ax} x{s:.3g}" for ax, s in zip(cfg.axes, scales)))
    for rate in args.rates:
        st = sensor(used, rate, scales, args.noise)
        cal, meas = calibrate_trials(success_trials(st, cfg), cfg, args.rule)
        true = {ax: s * ref[ax] for ax, s in zip(cfg.axes, scales)}
        r = cal.ratios(true)
        lo, hi = min(v.min() for v in r.values()), max(v.max() for v in r.values())
        hit = lo >= 0.85 and hi <= 1.15
        print(f"  {rate:g} Hz: calibrated / true thresholds {lo:.2f}-{hi:.2f} "
              f"({'within' if hit else 'NOT within'} 15 %): "
              + "  ".join(f"{ax} " + " ".join(f"{v:.2f}" for v in r[ax]) for ax in cfg.axes))
        rows = check(st, cfg, cal, args.folds, augment=NoiseAugment(args.augment_noise),
                     n_jobs=args.jobs)
        for line in table(rows, args.folds, f"profile {cfg.profile.name!r}, not calibrated"):
            print("    " + line)
        by = {row.name: row for row in rows}
        c, u = by[PROPOSAL], by[GIVEN]
        good = (c.false_alarm_rate <= u.false_alarm_rate and c.alarmed_share >= u.alarmed_share
                and c.uncertain_share <= u.uncertain_share
                and c.balanced_accuracy >= u.balanced_accuracy)
        held = compare(c, u)[0] >= 0
        print(f"    calibrated at least as good as uncalibrated on every figure: "
              f"{'yes' if good else 'NO'}; not worse by the paired sign test: "
              f"{'yes' if held else 'NO'}", flush=True)
        ok = ok and hit and good
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", nargs="?", default=str(ROOT.parent / "shared/data/hiro_snap"))
    ap.add_argument("--rule", choices=RULES, default=DEFAULT_RULE)
    ap.add_argument("--repeats", type=int, default=5, help="CV repeats (default 5)")
    ap.add_argument("--scales", type=float, nargs="*", default=[10.0, 0.1])
    ap.add_argument("--splits", type=int, default=5, help="held-out halvings (default 5)")
    ap.add_argument("--no-cv", action="store_true", help="thresholds only, no CV")
    ap.add_argument("--shares", action="store_true", help="print the rule's constants only")
    ap.add_argument("--max-iterations", type=int, default=MAX_ITERATIONS,
                    help="segmentations of the cut-off fixed point (1: segment once with the "
                         f"taxonomy's ss_cutoff; default {MAX_ITERATIONS})")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--hidden", action="store_true", help="the hidden-like sensor case only")
    ap.add_argument("--rates", type=float, nargs="*", default=[1000.0, 500.0])
    ap.add_argument("--trials", type=int, default=0,
                    help="--hidden: trials per class (default 0: all)")
    ap.add_argument("--folds", type=int, default=FOLDS, help="--hidden: the check's folds")
    ap.add_argument("--seed", type=int, default=0, help="--hidden: scales and trial draw")
    ap.add_argument("--noise", choices=("absolute", "relative"), default="absolute",
                    help="--hidden: the sensor noise the same on every axis whatever its scale "
                         "(default) or scaled with it")
    ap.add_argument("--augment-noise", type=int, default=0, metavar="K",
                    help="--hidden: the check's classifiers train as rcbht train "
                         "--augment-noise K (default 0, as rcbht train's)")
    args = ap.parse_args(argv)
    start = time.time()
    cfg = load_config("online")
    trials = load(args.data, cfg)
    if args.hidden:
        ok = hidden(trials, cfg, args)
        print(f"targets {'met' if ok else 'NOT met'} ({time.time() - start:.0f} s)")
        return 0
    succ = success_trials(trials, cfg)
    meas = [measure(t, cfg) for t in succ]
    if args.shares:
        print_shares(meas, cfg)
        return 0
    ref = published(cfg)
    its = {"max_iterations": args.max_iterations}
    cal, meas = calibrate_trials(succ, cfg, args.rule, **its)
    print(f"rule '{args.rule}'; {len(trials)} trials, calibrated on {describe(meas)}")
    print("calibrated / published [pimp bpos mpos spos] per axis:")
    print(f"  all successes (in sample)   {ratio_line(cal, ref)}; contact force "
          f"{cal.contact_force:.3g} N; {cal.iterations} segmentations")
    if args.splits > 0:
        ho = held_out(meas, cfg, args.rule, args.splits)
        print(f"  held-out halves ({args.splits}), range  "
              + "  ".join(f"{ax} {lo:.2f}-{hi:.2f}" for ax, (lo, hi) in ho.items()))
    for dom in ("SIM", "REAL"):
        part = [m for m in meas if domain_of(m.dataset) == dom]
        if part:
            c, _ = calibrate_trials([t for t in succ if domain_of(t.dataset) == dom], cfg,
                                    args.rule, **its)
            print(f"  {dom} successes only ({len(part)})  {ratio_line(c, ref)}")
    base = float(cfg.prim["ss_cutoff"])
    segs = {ax: len(v) for ax, v in pooled(meas, cfg.axes)[0].items()}
    scaled_sets = {}
    for a in args.scales:
        st = scaled(trials, a)
        sc, _ = calibrate_trials(success_trials(st, cfg), cfg, args.rule, **its)
        scaled_sets[a] = (st, sc)
        count = " ".join(f"{ax} {sc.segments[ax] / segs[ax]:.2f}" for ax in cfg.axes)
        print(f"  forces x{a:g}: calibrated / ({a:g} x published)  {ratio_line(sc, ref, a)}")
        cut = " ".join(f"{ax} {v / (a * a * base):.2f}" for ax, v in sc.ss_cutoff.items())
        print(f"      raw segments / unscaled: {count}; contact force "
              f"{sc.contact_force:.3g} N = {sc.contact_force / (a * CONTACT_N):.2f} x "
              f"{a:g} x {CONTACT_N:g} N; ss_cutoff / ({a:g}^2 x {base:g}): {cut} "
              f"({sc.iterations} segmentations{'' if sc.converged else ', not converged'})")
    if not args.no_cv:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            sets = [("published", trials, cfg),
                    ("calibrated", trials, calibrated_config(cfg.task, cal, folder))]
            for a, (st, sc) in scaled_sets.items():
                sets.append((f"x{a:g} calibrated", st, calibrated_config(cfg.task, sc, folder)))
                sets.append((f"x{a:g} published", st, cfg))
            scores = {}
            for name, ts, c in sets:
                scores[name] = cv_scores(encode(ts, c, args.jobs), args.repeats)
                print(f"  ... CV {name} done ({time.time() - start:.0f} s)", flush=True)
        print_cv(scores, args.repeats)
    print(f"({time.time() - start:.0f} s)")
    return 0


def print_cv(scores: dict[str, dict], repeats: int) -> None:
    names = list(scores)
    base = scores[names[0]]
    print(f"balanced accuracy, {repeats}x stratified 5-fold CV (mean over repetitions, %); "
          f"in brackets: difference to '{names[0]}' (points)")
    print(f"  {'domain':<9} {'checkpoint':<10} " + " ".join(f"{n:>20}" for n in names))
    for key, (m0, _) in base.items():
        cells = [f"{100 * m0:>20.1f}"]
        for n in names[1:]:
            m = scores[n].get(key, (float("nan"), 0))[0]
            cells.append(f"{100 * m:>12.1f} ({100 * (m - m0):+5.1f})")
        print(f"  {key[0]:<9} {key[1]:<10} " + " ".join(cells))
    for n in names[1:]:
        diffs = [100 * (scores[n][k][0] - base[k][0]) for k in base if k in scores[n]]
        print(f"  {n}: largest |difference| {max(abs(d) for d in diffs):.1f} points")


if __name__ == "__main__":
    raise SystemExit(main())
