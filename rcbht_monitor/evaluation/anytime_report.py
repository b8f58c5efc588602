"""The anytime protocol's report: ``anytime.md`` (tables of every domain, the comparison
policies, the targets), ``anytime.json``, the curve and example figures; :func:`run_anytime`
runs the protocol (:mod:`.anytime`) and writes it."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rcbht_monitor.evaluation.anytime import (
    FASTER_GRIDS,
    MISS_REASONS,
    SINGLE_DOMAIN,
    anytime_protocol,
)
from rcbht_monitor.evaluation.formatting import jsonable, number, percent
from rcbht_monitor.features.stream import EVAL_PERIOD
from rcbht_monitor.taxonomy.task import Task
from rcbht_monitor.viz.anytime import plot_alarm_curve, plot_examples


def _figure(v: float | None, pct: bool = False, unit: str = "") -> str:
    """A share as a percentage (``pct``), else a number with ``unit``."""
    return percent(v) if pct else number(v, unit)


def _summary_rows(metrics: dict, doms: Sequence[str], rows: Sequence[tuple],
                  part: str | None = None) -> list[str]:
    """Table rows of each domain's summary (``part``: a comparison policy's instead): per row
    ``(key, name, pct, unit)`` the mean over repeats [min, max] per domain."""
    lines = []
    for key, name, pct, unit in rows:
        cells = []
        for d in doms:
            res = metrics["domains"][d]
            s = (res[part] if part else res)["summary"][key]
            txt = (f"{_figure(s['mean'], pct, unit)} [{_figure(s['min'], pct)}, "
                   f"{_figure(s['max'], pct)}]")
            if s["undefined"]:
                txt += f" (n/a in {s['undefined']} repeats)"
            cells.append(txt)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def write_anytime_report(metrics: dict, out_dir: str | Path) -> Path:
    """Write ``anytime.md``, ``anytime.json``, ``anytime_curve.png`` and one
    ``anytime_examples_<DOMAIN>.png`` per domain; returns the path of ``anytime.md``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics = jsonable(metrics)
    (out / "anytime.json").write_text(json.dumps(metrics, indent=1, sort_keys=True))
    plot_alarm_curve(metrics, out / "anytime_curve.png")
    lines = ["# Anytime failure detection", "",
             f"Profile `{metrics['profile']}`, evaluation every {metrics['eval_period']} s of "
             f"message time (grid from the first sample), repeated stratified 5-fold CV by "
             f"trial, {metrics['repeats']} repeats, seed {metrics['seed']}, per domain "
             f"({', '.join(metrics['domains'])}). Every figure is the mean over repeats "
             "[min, max]; medians and p90 count a failure that never alarmed as 'never' "
             "(n/a when that is where the quantile lands). Delay from contact is over the "
             f"failures that have a contact (|F| {metrics['contact_threshold_n']} N off its "
             "start level); negative = the alarm came before contact.", "",
             f"Task `{metrics.get('task', '')}`, states: "
             + ", ".join(f"`{s}`" for s in metrics.get("states", [])) + ".",
             "", "## Design", "",
             "- Prefixes: the encoding of exactly the samples up to each grid time (streaming "
             "`Encoder.snapshot()`), states counted from their first sample.",
             "- Features: label counts of segments, motion composites and LLBs per axis over "
             f"the trailing {metrics['trailing_window']} s (per second), the current state and "
             "the whole prefix (shares), signal range per axis per window, state one-hot, "
             f"log(1 + time in state); the first {metrics['warmup']} s are outside every "
             "window (SIM start transient).",
             "- Labels: success prefixes 0; failure prefixes 1 from first contact on, earlier "
             "ones left out of training.",
             f"- Model: standardised L2 logistic regression (C={metrics.get('c_reg')}, "
             "class-balanced) + Platt sigmoid on out-of-fold decision values (inner 3-fold "
             "split by trial).",
             "- Policy (the monitor's): only at evaluations at or after the causal first "
             "contact (detected on the samples up to the grid time), k consecutive such "
             "evaluations >= the threshold of their state (one for the first state, one for "
             f"the later states); per k in {metrics['k_choices']} each threshold is the "
             "smallest with no false alarm among the training successes' gated evaluations "
             f"it governs (out-of-fold p), + {metrics['margin_logit']} in logit; then the k "
             "with most training failures alarmed, then the earliest median alarm. A "
             "novel prefix (RMS distance to its 3rd nearest training trial's rows at/after "
             "contact above the 0.98 quantile of the training trials' leave-one-trial-out "
             "scores) does not count and breaks the run (the novelty gate).",
             "", "## Targets", "",
             "| target | measured | met (worst repeat) | met (mean) |", "|---|---|---|---|"]
    if not metrics["targets"]:
        lines[-2:] = ["None: the targets are stated for the HIRO domains (SIM, REAL) only."]
    yes = {True: "yes", False: "**no**", None: "(stated)"}
    for t in metrics["targets"]:
        mean = f"mean {number(t['mean'])}, " if t.get("mean") is not None else ""
        lines.append(f"| {t['target']} | {mean}{t['statistic']} {number(t['measured'])} | "
                     f"{yes[t['met']]} | {yes[t.get('met_by_mean')]} |")
    lines += ["", "## Per domain", ""]
    rows = (("false_alarm_rate", "false-alarm rate on successes", True, ""),
            ("alarmed_share", "failures alarmed before their end", True, ""),
            ("alarms_before_contact", "alarms before first contact (failures)", False, ""),
            ("alarmable_share", "alarmed / contact-alarmable failures", True, ""),
            ("alarmable_delay_contact_median", "median delay after contact, alarmable "
             "failures (misses: never)", False, " s"),
            ("delay_start/median", "median delay from trial start", False, " s"),
            ("delay_start/p90", "p90 delay from trial start", False, " s"),
            ("delay_contact/median", "median delay from first contact", False, " s"),
            ("delay_contact/p90", "p90 delay from first contact", False, " s"),
            ("fraction/median", "median alarm time / trial duration", False, ""),
            ("fraction/p90", "p90 alarm time / trial duration", False, ""),
            ("delay_start/median_alarmed", "median delay from start, alarmed only", False,
             " s"),
            ("delay_contact/median_alarmed", "median delay from contact, alarmed only", False,
             " s"),
            ("fraction/median_alarmed", "median fraction, alarmed only", False, ""))
    doms = [d for d, r in metrics["domains"].items() if "summary" in r]
    lines += ["| | " + " | ".join(doms) + " |", "|---" * (len(doms) + 1) + "|"]
    info = [("trials (successes / failures)", lambda r: f"{r['trials']} ({r['successes']} / "
             f"{r['failures']})"),
            ("grid prefixes", lambda r: str(r["prefixes"])),
            ("failures without contact", lambda r: str(r["failures_without_contact"])),
            ("failures with a grid evaluation at/after contact (ceiling without "
             "pre-contact alarms)", lambda r: "{} ({:.1f} %)".format(
                 r["failures_scored_after_contact"],
                 100 * r["failures_scored_after_contact"] / max(r["failures"], 1))),
            ("oracle alarming at the first evaluation at/after contact: median alarm time "
             "/ duration", lambda r: number(r["contact_ceiling"]["oracle_fraction_median"])),
            ("contact ceiling on a 0.1 / 0.05 / 0.02 s grid (share of failures with an "
             "evaluation at/after contact)", lambda r: " / ".join(
                 percent(r["contact_ceiling"]["oracle_alarmed_share_by_grid"][str(p)])
                 for p in FASTER_GRIDS)),
            ("failures whose contact comes after half the trial",
             lambda r: percent(r["contact_ceiling"]["contact_after_half_share"])),
            ("failures whose recording ends within 0.3 s of contact",
             lambda r: percent(r["contact_ceiling"]["end_soon_after_contact_share"])),
            ("median duration success / failure", lambda r: "{:.1f} s / {:.1f} s".format(
                r["median_duration_s"]["success"], r["median_duration_s"]["failure"])),
            ("median first contact", lambda r: number(r["median_contact_s"], " s"))]
    for name, fn in info:
        lines.append(f"| {name} | " + " | ".join(fn(metrics["domains"][d]) for d in doms) + " |")
    lines += _summary_rows(metrics, doms, rows)
    lines.append("| contact-alarmable failures missed, per repeat: blocked by the novelty gate / "
                 "after contact in the first state / after contact in later states only | "
                 + " | ".join(" / ".join(
                     number(metrics["domains"][d]["summary"][f"alarmable_missed_by_reason/{m}"]
                            ["mean"]) for m in MISS_REASONS) for d in doms) + " |")
    lines += ["", "## For comparison: without the novelty gate", "",
              "The same models, folds and policies, the novelty gate left out (the policy of "
              "bundle format rcbht.model/4).", "",
              "| | " + " | ".join(doms) + " |", "|---" * (len(doms) + 1) + "|"]
    lines += _summary_rows(metrics, doms, rows[:5], "no_novelty_gate")
    lines += ["", "## For comparison: the ungated policy", "",
              "The same models and folds; alarm at k consecutive evaluations >= one "
              "threshold, contact or not (shipped up to bundle format rcbht.model/3), chosen "
              "on the same out-of-fold p: per k the smallest threshold with at most "
              f"floor({metrics.get('fa_tolerance', 0):.3g} n) false alarms on the n training "
              f"successes, + {metrics['margin_logit']} in logit.", "",
              "| | " + " | ".join(doms) + " |", "|---" * (len(doms) + 1) + "|"]
    lines += _summary_rows(metrics, doms, rows[:5], "ungated_policy")
    lines += ["", "## Policies chosen on the training folds", ""]
    for d in doms:
        r = metrics["domains"][d]
        ks = sorted({p["k"] for p in r["policies"]})
        first = [p["threshold_first_state"] for p in r["policies"]]
        later = [p["threshold_later"] for p in r["policies"]]
        chosen = [p["k"] for p in r["policies"]]
        lines.append(f"- {d}: k in {ks} (most often {max(ks, key=chosen.count)}), "
                     f"first-state threshold {min(first):.6g} - {max(first):.6g} (median "
                     f"{np.median(first):.6g}), later states {min(later):.6g} - "
                     f"{max(later):.6g} (median {np.median(later):.6g}); model fit "
                     f"{r['fit_seconds_mean']:.1f} s per fold.")
        if r["false_alarm_trials"]:
            lines.append(f"  - successes with a false alarm in some repeat: "
                         f"{', '.join(r['false_alarm_trials'])}")
        lines.append(f"  - failures missed in some repeat: {len(r['missed_failures'])}")
    lines += ["", "## Figures", "", "- `anytime_curve.png`: false-alarm rate against median "
              "delay while sweeping one threshold for every state (each fold keeps its own "
              "model, k and the contact gate).", ""]
    for d in doms:
        name = f"anytime_examples_{d}.png"
        plot_examples(d, metrics["domains"][d], out / name)
        lines.append(f"- `{name}`: p_failure over time for 2 successes and 3 failures "
                     "(repeat 0), alarm marked.")
    timing = metrics.get("timing", {})
    lines += ["", f"Run time: prefix tables {timing.get('prefix_tables_s', 0):.0f} s (cached "
              f"after the first run), total {timing.get('total_s', 0):.0f} s."]
    path = out / "anytime.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def run_anytime(trials: Sequence[Any], out: str | Path, task: Task | str | Path | None = None,
                profile: str | None = None, repeats: int = 3, seed: int = 0,
                progress: bool = False, eval_period: float = EVAL_PERIOD,
                domain: str = SINGLE_DOMAIN) -> dict:
    """Run :func:`anytime_protocol` and write its report (``rcbht evaluate --protocol
    anytime``).

    Args:
        trials: the trials, loaded as every protocol loads its inputs (``rcbht evaluate``).
        out: the report's folder (created).
        task, profile, repeats, seed, progress, eval_period, domain: as
            :func:`anytime_protocol`.

    Returns:
        The metrics.

    Raises:
        ValueError: no trials, or as :func:`anytime_protocol`.
    """
    if not trials:
        raise ValueError("no trials found under the given paths")
    metrics = anytime_protocol(trials, repeats=repeats, seed=seed, profile=profile,
                               eval_period=eval_period, progress=progress, task=task,
                               domain=domain)
    write_anytime_report(metrics, out)
    return metrics
