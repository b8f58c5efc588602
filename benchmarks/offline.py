"""Offline vs streaming encoding speed, the online == offline check, the composer core's
time per state checkpoint, and the compute of the state path per state verdict.

    python benchmarks/offline.py DATASET... [--profile online] [--limit N] [--composer]
    python benchmarks/offline.py DATASET... --state-path

prints one JSON report (``make bench`` runs it on the dev data)."""

from __future__ import annotations

import math
import platform
import time
from collections.abc import Iterable
from itertools import islice

import numpy as np

from rcbht_monitor.io.trials import Trial, iter_trials
from rcbht_monitor.taxonomy.config import TaxonomyConfig, load_config
from rcbht_monitor.taxonomy.encoder import Encoder, Encoding, encode


def encodings_equal(a: Encoding, b: Encoding) -> bool:
    """Same layers (every field, exactly), same state vector and HLB vector."""
    if a.state_vector != b.state_vector or a.hlb != b.hlb or a.axes.keys() != b.axes.keys():
        return False
    for ax, la in a.axes.items():
        lb = b.axes[ax]
        if (la.segments != lb.segments or la.primitives != lb.primitives
                or la.composites != lb.composites or la.behaviors != lb.behaviors):
            return False
    return True


def _config(profile: str | TaxonomyConfig | None) -> TaxonomyConfig:
    return profile if isinstance(profile, TaxonomyConfig) else load_config(profile)


def stream_checkpoints(trial: Trial, profile: str | TaxonomyConfig | None = None,
                       timings: list[int] | None = None) -> list[tuple[int, int, Encoding]]:
    """Stream a trial sample by sample; snapshot just before each state start and at the end.

    Returns ``(n_samples, n_states, snapshot)`` per checkpoint. Per-sample push times (ns) are
    appended to ``timings`` when given. ``profile``: a profile of the default task, or a
    configuration.
    """
    cfg = _config(profile)
    enc = Encoder(cfg)
    states = trial.reached_states()
    out = []
    j = 0
    clock = time.perf_counter_ns
    for k in range(len(trial.t)):
        t = float(trial.t[k])
        while j < len(states) and states[j][1] <= t:
            if k > 0:
                out.append((k, j, enc.snapshot()))
            enc.push_state(*states[j])
            j += 1
        row = trial.wrench[k]
        if timings is None:
            enc.push(t, row)
        else:
            t0 = clock()
            enc.push(t, row)
            timings.append(clock() - t0)
    out.append((len(trial.t), j, enc.finish()))
    return out


def check_online_offline(trial: Trial, profile: str | TaxonomyConfig | None = None,
                         timings: list[int] | None = None) -> bool:
    """True when every streaming checkpoint equals the offline encoding of its prefix."""
    cfg = _config(profile)
    states = trial.reached_states()
    for n, j, snap in stream_checkpoints(trial, cfg, timings):
        offline = encode(trial.t[:n], trial.wrench[:n], states[:j], config=cfg)
        if not encodings_equal(snap, offline):
            return False
    return True


def _offline_seconds(trials: list[Trial], profile: str | None, repeat: int) -> float:
    cfg = load_config(profile)
    best = float("inf")
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        for tr in trials:
            encode(tr.t, tr.wrench, tr.states(), config=cfg)
        best = min(best, time.perf_counter() - t0)
    return best


def run_bench(paths: Iterable[str], profile: str | None = "online", limit: int | None = None,
              repeat: int = 3, progress: bool = True) -> dict:
    """Measure offline samples/s and online µs/sample; check online == offline on all trials."""
    from tqdm import tqdm

    warnings: list[str] = []
    trials = list(islice(iter_trials(list(paths), report=lambda w: warnings.append(str(w))),
                         limit))
    if not trials:
        raise ValueError("no trials found in the given paths")
    n_samples = sum(len(t.t) for t in trials)
    offline_s = _offline_seconds(trials, profile, repeat)
    timings: list[int] = []
    mismatched = []
    for tr in tqdm(trials, desc="online vs offline", disable=not progress, unit="trial"):
        if not check_online_offline(tr, profile, timings):
            mismatched.append(tr.id)
    us = np.asarray(timings) / 1000.0
    return {
        "profile": load_config(profile).profile.name,
        "trials": len(trials),
        "samples": n_samples,
        "offline_seconds": round(offline_s, 4),
        "offline_samples_per_s": round(n_samples / offline_s),
        "speedup_vs_original": round(n_samples / offline_s / 940.0, 1),
        "online_us_per_sample": {"median": round(float(np.median(us)), 2),
                                 "p99": round(float(np.percentile(us, 99)), 2),
                                 "max": round(float(us.max()), 2)},
        "online_equals_offline": not mismatched,
        "mismatched_trials": mismatched,
        "warnings": len(warnings),
        "machine": machine(),
    }


def machine() -> dict:
    """What the figures were measured on, the build of the taxonomy layers included, and how
    fast this machine runs a fixed loop right now (:func:`cpu_probe_ms`)."""
    from rcbht_monitor.taxonomy import COMPILED

    return {"python": platform.python_version(),
            "cpu": platform.processor() or platform.machine(),
            "taxonomy": "compiled (mypyc)" if COMPILED else "Python sources",
            "cpu_probe_ms": cpu_probe_ms()}


def cpu_probe_ms() -> float:
    """Milliseconds a fixed pure-Python loop takes now (best of 3): on a shared or throttled
    host the same run of a benchmark is slower when this is, so it is reported with it."""
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        sum(i * i for i in range(300_000))
        best = min(best, time.perf_counter() - t0)
    return round(1000 * best, 1)


def pct(a: list[float]) -> dict:
    """p50, p99 and max of timings (ms), rounded to 0.01."""
    return {"p50": round(float(np.percentile(a, 50)), 2),
            "p99": round(float(np.percentile(a, 99)), 2), "max": round(max(a), 2)}


def composer_bench(trials: list[Trial], profile: str | None = "online") -> dict:
    """The composer core's time per state checkpoint (rebuilding every layer and counting),
    on its settled rows and from scratch, in one run: both cores get the same messages, in
    turn; every pair of summaries must be equal."""
    from rcbht_monitor.online.composer import ComposerCore
    from rcbht_monitor.online.segmenter import segmenter_messages

    cfg = load_config(profile)
    times: dict[str, list[float]] = {"settled": [], "scratch": []}
    equal = True
    for tr in trials:
        cores = {"settled": ComposerCore(cfg), "scratch": ComposerCore(cfg, settle=False)}
        for m in segmenter_messages(tr, cfg):
            if m["kind"] != "checkpoint" or m["checkpoint"] == "end":
                for core in cores.values():
                    if m["kind"] != "checkpoint":
                        core.primitive(m)
                continue
            got = {}
            for name, core in cores.items():
                t0 = time.perf_counter()
                got[name] = core.checkpoint(m)["summary"]
                times[name].append(1000 * (time.perf_counter() - t0))
            equal = equal and got["settled"] == got["scratch"]

    ms = {name: pct(a) for name, a in times.items()}
    return {"profile": cfg.profile.name, "trials": len(trials), "machine": machine(),
            "state_checkpoints": len(times["settled"]), "checkpoint_ms": ms,
            "scratch_over_settled": {k: round(ms["scratch"][k] / ms["settled"][k], 2)
                                     for k in ("p50", "p99", "max")},
            "summaries_equal": equal}


def state_path_bench(trials: list[Trial], profile: str | None = "online") -> dict:
    """The compute between a state message and its verdict, per state that a later one
    closes, as the default layout runs it in one process (no ROS, no waiting): the segmenter
    core from the state message to the checkpoint (the first sample after it, the Approach
    pattern features), the composer core's summary, the monitor core's verdict (shipped
    bundle). p50/p99/max ms of each and of their sum: the floor under the ROS latency."""
    from rcbht_monitor.io.playback import playback_of
    from rcbht_monitor.learn.bundle import load_bundle
    from rcbht_monitor.online.composer import ComposerCore
    from rcbht_monitor.online.monitor import MonitorCore
    from rcbht_monitor.online.segmenter import SegmenterCore

    cfg = load_config(profile)
    bundle = load_bundle(None)
    bundle.warm_up()
    ms: dict[str, list[float]] = {"segmenter": [], "composer": [], "monitor": [], "total": []}
    for tr in trials:
        play = playback_of(tr)
        seg, composer, monitor = SegmenterCore(cfg), ComposerCore(cfg), MonitorCore(bundle)
        seg.set_trial_name(play.trial_id)
        for k, names in play.events():
            t0 = time.perf_counter()
            out = [m for name in names for m in seg.state(name, 2 * k + 1)]
            out += seg.wrench(round(float(play.t[k]) * 1e9), play.wrench[k].tolist(), 2 * k + 2)
            t1 = time.perf_counter()
            for m in out:
                if m["kind"] != "checkpoint":
                    composer.primitive(m)
                    continue
                t2 = time.perf_counter()
                summary = composer.checkpoint(m)
                t3 = time.perf_counter()
                monitor.summary(summary)
                t4 = time.perf_counter()
                if m["checkpoint"] != "end":  # a state's verdict (the end waits for quiet)
                    stages = (t1 - t0, t3 - t2, t4 - t3)
                    for name, x in zip(ms, (*stages, sum(stages))):
                        ms[name].append(1000 * x)

    return {"profile": cfg.profile.name, "trials": len(trials), "machine": machine(),
            "state_verdicts": len(ms["total"]), "compute_ms": {k: pct(a) for k, a in ms.items()}}


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json

    from rcbht_monitor.taxonomy.config import default_profile

    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("datasets", nargs="+", help="dataset or trial folders")
    ap.add_argument("--profile", choices=sorted(load_config().task.profiles),
                    default=default_profile(),
                    help="taxonomy threshold profile (default: %(default)s)")
    ap.add_argument("--limit", type=int, default=None, help="at most this many trials")
    ap.add_argument("--repeat", type=int, default=3,
                    help="offline timing repetitions (best of; default 3)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--composer", action="store_true",
                    help="instead: the composer core's time per state checkpoint, on its "
                    "settled rows and from scratch (p50/p99/max ms and their ratio)")
    ap.add_argument("--state-path", action="store_true",
                    help="instead: the compute of the state path per state verdict (segmenter, "
                    "composer and monitor cores, p50/p99/max ms)")
    args = ap.parse_args(argv)
    if args.state_path:
        trials = list(islice(iter_trials(args.datasets), args.limit))
        if not trials:
            raise SystemExit("no trials found in the given paths")
        print(json.dumps(state_path_bench(trials, args.profile), indent=1))
        return 0
    if args.composer:
        trials = list(islice(iter_trials(args.datasets), args.limit))
        if not trials:
            raise SystemExit("no trials found in the given paths")
        result = composer_bench(trials, args.profile)
        print(json.dumps(result, indent=1))
        return 0 if result["summaries_equal"] else 1
    result = run_bench(args.datasets, profile=args.profile, limit=args.limit,
                       repeat=args.repeat, progress=not args.quiet)
    print(json.dumps(result, indent=1))
    return 0 if result["online_equals_offline"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
