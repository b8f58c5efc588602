"""Verdict agreement across sensor rates: the dev trials as a
sensor at another rate records them (:func:`rcbht_monitor.io.synthetic.at_rate`:
interpolated, with or without its per-sample noise of 0.02 N / 0.002 N·m), played through
the nodes' cores (segmenter -> composer -> monitor, in one process; each verdict is also
checked against ``rcbht predict`` on the same converted trial), get the verdicts of a
bundle; printed: the share of checkpoints whose verdict equals the one of the original
200 Hz trial (acceptance: >= 99 %), both the classifier's side (``p_failure >= 0.5``) and the
decision's outcome (success, failure or uncertain), how many outcomes turned from success to
failure or back ("opposite"; the other changes are to or from uncertain), the share of
checkpoints the segmenter flags ``sparse-samples`` (a sensor slower than the task's period:
WARN, incomplete, never an alarm), the confident verdicts (complete, success or failure),
how many of those differ from the 200 Hz outcome, and the trials whose latched alarm from
checkpoint verdicts (a confident failure at any checkpoint) differs from the 200 Hz one.
For every noisy case of a faster sensor, two *noise twins* of each trial
(:func:`rcbht_monitor.io.synthetic.noise_twin`: the 200 Hz trial with the noise the sensor's
samples keep after averaging to the period, i.e. the same noise and no rate conversion) give
the outcome agreement at equal noise ("vs twin": the rate conversion's own effect) and its
ceiling ("twins": two noise draws at 200 Hz, what the noise alone changes).

    python benchmarks/rates.py [DATA] [--model M] [--per-dataset 10] [--rates 1000 500 100]
                               [--seeds 0 1 2] [--flips] [--held-out K [--task T]]
                               [--jobs 2]

DATA: the HIRO dev data (default ../shared/data/hiro_snap); ``--per-dataset N`` trials of
each dataset spread over its sorted folders (0: all). Checkpoint verdicts only (the anytime
alarm is not compared). About 1 min for 10 per dataset, 3 seeds, on 2 cores. The shipped
bundle was trained on every dev trial; ``--held-out K`` trains K bundles on stratified
folds of the picked trials instead (``rcbht train --augment-noise 4``, no anytime model) and
judges each trial with the one that did not see it (``--task``: trained for that task, e.g.
``config/tasks/hiro_snap_noisy.yaml``, the online thresholds with a noise floor)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from rcbht_monitor.features.checkpoints import EncodedTrial
from rcbht_monitor.io.synthetic import FORCE_NOISE, MOMENT_NOISE, at_rate, noise_twin
from rcbht_monitor.io.trials import find_trials, load_trial
from rcbht_monitor.learn.bundle import load_bundle
from rcbht_monitor.learn.policy import checkpoint_alarms
from rcbht_monitor.learn.uncertainty import NOVEL
from rcbht_monitor.online.composer import ComposerCore
from rcbht_monitor.online.monitor import MonitorCore
from rcbht_monitor.online.segmenter import segmenter_messages

ROOT = Path(__file__).resolve().parents[1]
TWIN_SEED = 1_000_003  # the noise twins' seeds: TWIN_SEED * k + the case's seed


def pick(dataset: Path, n: int) -> list[Path]:
    """``n`` trial folders of a dataset spread evenly over its sorted folders (0: all)."""
    folders, _ = find_trials(dataset)
    if n <= 0 or n >= len(folders):
        return folders
    idx = np.linspace(0, len(folders) - 1, n).round().astype(int)
    return [folders[i] for i in sorted(set(idx))]


def _verdicts(bundle, et: EncodedTrial) -> dict[str, tuple[float, str, str | None]]:
    """Per checkpoint: p_failure, the outcome and its uncertain reason."""
    return {v["checkpoint"]: (v["p_failure"], v["outcome"], v["uncertain_reason"])
            for v in bundle.predict_trial(et, anytime=False)}


def online_verdicts(bundle, trial) -> dict[str, tuple[float, str, str | None, bool,
                                                      list[str]]]:
    """Per checkpoint, what the nodes' cores (segmenter -> composer -> monitor, in one
    process) publish for ``trial`` played at its own rate: p_failure, the outcome, its
    uncertain reason, whether the verdict is complete, its flags (e.g. ``sparse-samples``)."""
    import json

    comp, mon = ComposerCore(bundle.config), MonitorCore(bundle)
    out = {}
    for m in segmenter_messages(trial, bundle.config):
        if m["kind"] == "checkpoint":
            v = mon.summary(json.loads(json.dumps(comp.checkpoint(m))))
            if v:
                out[v["checkpoint"]] = (v["p_failure"], v["outcome"], v["uncertain_reason"],
                                        v["complete"], v["flags"])
        elif m["kind"] == "primitive":
            comp.primitive(m)
    return out


def _agreement(rows: list, k: int) -> tuple[int, int, int, int, int, list[str]]:
    """Case ``k`` against the 200 Hz verdicts: checkpoints, same side of 0.5, same outcome,
    outcome success <-> failure (the others changed to or from uncertain), outcomes the
    novelty gate changed (``novel-input`` on one side only), the changed ones."""
    n = side = outcome = opposite = novel = 0
    flips = []
    for tid, base, outs, *_ in rows:
        for cp, (p, o, why) in base.items():
            n += 1
            q, qo, qwhy = outs[k].get(cp, (None, None, None))[:3]
            same_side = q is not None and (p >= 0.5) == (q >= 0.5)
            side += same_side
            outcome += qo == o
            opposite += {o, qo} == {"success", "failure"}
            novel += qo != o and (why == NOVEL) != (qwhy == NOVEL)
            if not same_side or qo != o:
                flips.append(f"    {tid} {cp}: p_failure {p:.3f} {o} ({why}) -> "
                             f"{'missing' if q is None else f'{q:.3f} {qo} ({qwhy})'}")
    return n, side, outcome, opposite, novel, flips


def _alarms_differ(rows: list, k: int) -> int:
    """Case ``k``: the trials whose latched alarm from checkpoint verdicts (a confident
    failure at any checkpoint on input that may alarm, :func:`checkpoint_alarms`; the 200 Hz
    trials have no input flags) is not the one at 200 Hz. At a sensor slower than the period
    no verdict may alarm (``sparse-samples``), so every trial alarmed at 200 Hz counts."""
    differ = 0
    for _, base, outs, *_ in rows:
        was = any(checkpoint_alarms(o) for _, o, _ in base.values())
        now = any(checkpoint_alarms(v[1], v[4]) for v in outs[k].values())
        differ += was != now
    return differ


def _online_shares(rows: list, k: int) -> tuple[int, int, int, int]:
    """Case ``k`` as the nodes publish it: checkpoints, those flagged ``sparse-samples``,
    the confident verdicts (complete, outcome success or failure), the confident ones whose
    outcome differs from the 200 Hz one."""
    sparse = confident = wrong = 0
    n = 0
    for _, base, outs, *_ in rows:
        for cp, (_, o, _) in base.items():
            n += 1
            _, qo, _, complete, flags = outs[k].get(cp, (None, None, None, False, []))
            sparse += any(f.startswith("sparse-samples") for f in flags)
            if complete and qo in ("success", "failure"):
                confident += 1
                wrong += qo != o
    return n, sparse, confident, wrong


def _job(model, folder: Path, cases: list[tuple[float, bool, int]]):
    """The 200 Hz verdicts of a trial (``rcbht predict``'s), those the nodes publish for each
    ``(rate, noisy, seed)`` case, how many of the latter differ from ``rcbht predict`` on
    the same converted trial (p_failure or outcome: online == offline says 0) and, per noisy
    case of a faster sensor, the verdicts of two noise twins
    (:func:`~rcbht_monitor.io.synthetic.noise_twin`: the 200 Hz trial with that sensor's
    noise after averaging, other seeds; None for the other cases)."""
    bundle = load_bundle(model)
    trial = load_trial(folder, task=bundle.task)
    base = _verdicts(bundle, EncodedTrial.of(trial, bundle.config))
    out, twins, differ = [], [], 0
    for rate, noisy, seed in cases:
        fn, mn = (FORCE_NOISE, MOMENT_NOISE) if noisy else (0.0, 0.0)
        z = at_rate(trial, rate, seed, force_noise=fn, moment_noise=mn)
        online = online_verdicts(bundle, z)
        offline = _verdicts(bundle, EncodedTrial.of(z, bundle.config))
        differ += sum(online.get(cp, (None,) * 3)[:3] != v for cp, v in offline.items())
        out.append(online)
        faster = noisy and rate * bundle.config.task.sample_period >= 1
        twins.append(tuple(_verdicts(bundle, EncodedTrial.of(
            noise_twin(trial, rate, TWIN_SEED * k + seed), bundle.config)) for k in (1, 2))
            if faster else None)
    return trial.id, base, out, differ, twins


def _twin_agreement(rows: list, k: int) -> tuple[int, int, int] | None:
    """Case ``k`` at equal noise: checkpoints, those whose outcome equals the one of a noise
    twin (the 200 Hz trial with the same noise per period: the rate conversion's own
    effect), those whose two twins agree (noise alone, no rate change); None without twins."""
    if any(r[4][k] is None for r in rows):
        return None
    n = vs_twin = twins = 0
    for _, base, outs, _, tw in rows:
        for cp in base:
            n += 1
            vs_twin += outs[k].get(cp, (None,) * 2)[1] == tw[k][0][cp][1]
            twins += tw[k][0][cp][1] == tw[k][1][cp][1]
    return n, vs_twin, twins


def held_out_models(folders: list[Path], folds: int, augment: int, tmp: Path,
                    seed: int = 0, task: str | None = None) -> list[tuple[str, list[Path]]]:
    """Bundles trained out of fold (``rcbht train``'s :func:`train_bundle` with
    ``--augment-noise augment``, no anytime model; for ``task``, None: the default one) on
    stratified folds of ``folders``: per fold, the bundle's file and its held-out trial
    folders."""
    from rcbht_monitor.evaluation.operator import stratified_splits
    from rcbht_monitor.features.labels import label_of
    from rcbht_monitor.learn.augment import NoiseAugment
    from rcbht_monitor.learn.training import train_bundle
    from rcbht_monitor.taxonomy.config import load_config

    cfg = load_config(None, task)
    encoded = [EncodedTrial.of(load_trial(f, task=cfg.task), cfg) for f in folders]
    y = np.array([label_of(e.trial) for e in encoded])
    out = []
    for k, (tr, te) in enumerate(stratified_splits(y, folds, seed)):
        bundle = train_bundle([encoded[i] for i in tr], cfg, seed, anytime=False, n_jobs=2,
                              augment=NoiseAugment(augment, seed=seed) if augment else None)
        path = tmp / f"fold{k}.npz"
        bundle.save(path)
        out.append((str(path), [folders[i] for i in te]))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", nargs="?", default=str(ROOT.parent / "shared/data/hiro_snap"))
    ap.add_argument("--model", default=None, help="bundle (default: the shipped one)")
    ap.add_argument("--per-dataset", type=int, default=10, help="trials per dataset (0: all)")
    ap.add_argument("--rates", type=float, nargs="+", default=[1000.0, 500.0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--no-clean", action="store_true", help="only the noisy cases")
    ap.add_argument("--flips", action="store_true", help="list every changed verdict")
    ap.add_argument("--held-out", type=int, default=0, metavar="K",
                    help="train K bundles out of fold on the picked trials (stratified) and "
                         "judge each trial with the bundle that did not see it")
    ap.add_argument("--augment-noise", type=int, default=4, metavar="K",
                    help="with --held-out: rcbht train's --augment-noise (the shipped: 4)")
    ap.add_argument("--task", default=None,
                    help="with --held-out: the task file the bundles are trained for (default: "
                         "hiro_snap; config/tasks/hiro_snap_noisy.yaml has a noise floor)")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)

    import tempfile

    import joblib

    data = Path(args.data)
    datasets = [p for p in sorted(data.iterdir()) if p.is_dir() and find_trials(p)[0]] or [data]
    folders = [f for ds in datasets for f in pick(ds, args.per_dataset)]
    cases = [(r, True, s) for r in args.rates for s in args.seeds]
    if not args.no_clean:
        cases += [(r, False, 0) for r in args.rates]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        if args.held_out:
            plan = [(m, f) for m, fs in held_out_models(folders, args.held_out,
                                                        args.augment_noise, Path(tmp),
                                                        task=args.task)
                    for f in fs]
            what = (f"{args.held_out} bundles trained out of fold (--augment-noise "
                    f"{args.augment_noise}, no anytime model, task "
                    f"{args.task or 'hiro_snap'}), each trial held out")
        else:
            plan = [(args.model, f) for f in folders]
            bundle = load_bundle(args.model)
            what = f"model {bundle.path} (sha256 {bundle.file_sha256[:12]})"
        rows = joblib.Parallel(n_jobs=args.jobs)(
            joblib.delayed(_job)(m, f, cases) for m, f in plan)
    took = time.perf_counter() - t0
    print(f"{what}, {len(folders)} trials ({args.per_dataset or 'all'} per dataset), "
          f"{took:.0f} s")
    print(f"noise: {FORCE_NOISE} N on forces, {MOMENT_NOISE} N·m on moments, per sample; "
          "converted trials judged as the nodes publish them (online cores), online != "
          f"offline: {sum(r[3] for r in rows)} verdicts")
    print(f"{'rate Hz':>8} {'noise':>6} {'seed':>5} {'checkpoints':>12} {'p side %':>9} "
          f"{'outcome %':>10} {'opposite':>9} {'novelty':>8} {'sparse %':>9} "
          f"{'confident':>10} {'conf. differ':>13} {'alarm differs':>14} {'vs twin %':>10} "
          f"{'twins %':>8}")
    shares: dict[tuple[float, bool], list[tuple[float, float]]] = {}
    twin_shares: dict[float, list[tuple[float, float]]] = {}
    for k, (rate, noisy, seed) in enumerate(cases):
        n, side, outcome, opposite, novel, flips = _agreement(rows, k)
        _, sparse, confident, wrong = _online_shares(rows, k)
        share = (side / n, outcome / n) if n else (float("nan"),) * 2
        shares.setdefault((rate, noisy), []).append(share)
        twin, cells = _twin_agreement(rows, k), f"{'-':>10} {'-':>8}"
        if twin and twin[0]:
            vs_twin, twins = twin[1] / twin[0], twin[2] / twin[0]
            twin_shares.setdefault(rate, []).append((vs_twin, twins))
            cells = f"{100 * vs_twin:>10.1f} {100 * twins:>8.1f}"
        print(f"{rate:>8g} {'yes' if noisy else 'no':>6} {seed if noisy else '-':>5} "
              f"{n:>12} {100 * share[0]:>9.1f} {100 * share[1]:>10.1f} {opposite:>9} "
              f"{novel:>8} {100 * sparse / max(n, 1):>9.1f} {confident:>10} {wrong:>13} "
              f"{_alarms_differ(rows, k):>14} {cells}")
        if args.flips and flips:
            print("\n".join(flips))
    ok = all(min(min(s) for s in v) >= 0.99 for v in shares.values())
    print("p side / outcome agreement per rate and noise, mean (worst seed): " + ", ".join(
        f"{r:g} Hz {'noisy' if z else 'clean'} "
        + " / ".join(f"{100 * np.mean([s[i] for s in v]):.1f} % "
                     f"({100 * min(s[i] for s in v):.1f})" for i in (0, 1))
        for (r, z), v in shares.items())
        + f"  -> {'meets' if ok else 'misses'} the >= 99 % acceptance at every seed")
    if twin_shares:
        print("at equal noise, outcome agreement mean (worst seed): " + ", ".join(
            f"{r:g} Hz vs its noise twin " + ", two twins ".join(
                f"{100 * np.mean([v[i] for v in vs]):.1f} % ({100 * min(v[i] for v in vs):.1f})"
                for i in (0, 1)) for r, vs in twin_shares.items()))
    print("novelty: changed outcomes the novelty gate made (novel-input on one side only; "
          "the others crossed p_failure 0.5 or the confident-failure threshold); sparse %: "
          "checkpoints the segmenter flags sparse-samples (WARN, incomplete, never an alarm); "
          "confident: complete verdicts with outcome success or failure; conf. differ: those "
          "whose outcome is not the 200 Hz one; alarm differs: trials (of "
          f"{len(rows)}) whose latched alarm from checkpoint verdicts (a confident failure "
          "anywhere) is not the one at 200 Hz")
    print("vs twin %: outcomes equal to those of the trial's noise twin (the 200 Hz trial with "
          "the noise the sensor's samples keep after averaging to the period, another seed: "
          "what the rate conversion changes at equal noise); twins %: two such twins agree "
          "(what the noise alone changes, no rate conversion: the ceiling of vs twin %)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
