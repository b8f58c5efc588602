"""Report text of the operator-level protocols (stratified CV, leave one session out,
boundary): tables for report.md, the targets, and their figures."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from rcbht_monitor.evaluation.formatting import NEVER, number, percent
from rcbht_monitor.viz.operator import plot_calibration, plot_tradeoff

TARGETS = (  # (protocol key, domain, summary key, op, bound, text)
    ("session", "SIM", "false_alarm_rate", "<=", 0.02,
     "trial-level false alarms, left-out-session successes ≤ 2 %"),
    ("operator", "SIM", "false_alarm_rate", "<=", 0.01,
     "trial-level false alarms, stratified CV successes (SIM) ≤ 1 %"),
    ("operator", "REAL", "false_alarm_rate", "<=", 0.01,
     "trial-level false alarms, stratified CV successes (REAL) ≤ 1 %"),
    ("operator", "SIM", "alarmed_share", ">=", 0.99, "SIM failures alarmed by their end ≥ 99 %"),
    ("operator", "REAL", "alarmed_share", ">=", 0.99,
     "REAL failures alarmed by their end ≥ 99 %"),
    ("session", "SIM", "alarmed_share", ">=", 0.99,
     "SIM failures alarmed by their end, session protocol ≥ 99 %"),
)
NAMES = {"operator": "stratified 5-fold CV", "session": "leave one session out",
         "thesis_operator": "thesis 50/50 split"}


def _s(v: float | None) -> str:
    """A figure with two decimals (its unit in the column's name); ``never`` for None."""
    return number(v, missing=NEVER)


def _mw(agg: Mapping[str, Any], key: str, fmt: Callable[[float | None], str] = percent
        ) -> str:
    a = agg[key]
    return f"{fmt(a['mean'])} ({fmt(a['worst'])})"


def _met(v: float | None, op: str, bound: float) -> str:
    if v is None:
        return "n/a"
    ok = v <= bound + 1e-12 if op == "<=" else v >= bound - 1e-12
    return "✓" if ok else "✗"


def target_rows(metrics: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Each target with its mean and worst repeat and whether each meets it."""
    rows = []
    for proto, dom, key, op, bound, text in TARGETS:
        res = metrics.get(proto, {}).get("domains", {}).get(dom, {})
        agg = res.get("summary", {}).get(key)
        if agg is None:
            continue
        rows.append({"target": text, "mean": agg["mean"], "worst": agg["worst"],
                     "met_mean": _met(agg["mean"], op, bound),
                     "met_worst": _met(agg["worst"], op, bound)})
    return rows


def _headline(metrics: Mapping[str, Any]) -> list[str]:
    lines = ["| protocol | domain | successes | false alarms | failures | alarmed by end | "
             "by half the trial | median alarm / duration | ≤ 0.2 s after contact | "
             "median delay after contact (s) | alarms before contact | uncertain |",
             "|---" * 12 + "|"]
    for proto in ("operator", "session", "thesis_operator"):
        for dom, res in metrics.get(proto, {}).get("domains", {}).items():
            if "summary" not in res:
                continue
            run = res["runs"][0]
            rows = [("", dom, res["summary"], run)]
            rows += [(f" — {k}", dom, v, run) for k, v in res.get("variants", {}).items()]
            if "parts" in res:  # the pooled run: only its per-domain figures
                rows = [(" — one model for both domains", f"{d} (of {dom})", v["summary"],
                         v["runs"][0]) for d, v in res["parts"].items()]
            for label, where, a, n in rows:
                lines.append(f"| {NAMES[proto]}{label} | {where} | {n['successes']} | "
                             f"{_mw(a, 'false_alarm_rate')} | {n['failures']} | "
                             + _when(a) + f" | {percent(a['uncertain_share']['mean'])} |")
    return lines


def _when(a: Mapping[str, Any]) -> str:
    count = (lambda v: "n/a" if v is None else f"{v:g}")  # noqa: E731
    return " | ".join((_mw(a, "alarmed_share"), _mw(a, "by_fraction/0.5"),
                       _mw(a, "fraction_median", _s), _mw(a, "by_contact_delay/0.2"),
                       _mw(a, "delay_contact_median", _s),
                       _mw(a, "alarms_before_contact", count)))


def _sweep(metrics: Mapping[str, Any]) -> tuple[list[str], dict[str, list]]:
    lines = ["| protocol, domain | checkpoint threshold | false alarms | alarmed by end | "
             "median delay after contact (s) |", "|---|---|---|---|---|"]
    curves = {}
    for proto in ("operator", "session"):
        for dom, res in metrics.get(proto, {}).get("domains", {}).items():
            if "sweep" not in res:
                continue
            name = f"{NAMES[proto]}, {dom}"
            curves[name] = res["sweep"]
            for row in res["sweep"]:
                lines.append(f"| {name} | {row['threshold']:g} | "
                             f"{_mw(row, 'false_alarm_rate')} | {_mw(row, 'alarmed_share')} | "
                             f"{_mw(row, 'delay_contact_median', _s)} |")
    return lines, curves


def _sessions(res: Mapping[str, Any]) -> list[str]:
    lines = []
    for dom, r in res.get("domains", {}).items():
        lines.append(f"- {dom}: sessions " + "; ".join(
            f"`{s}` (successes {v['successes']}, failures {v['failures']})"
            for s, v in r["sessions"].items()) + f"; {r['undated']} undated trials dealt "
            "round the folds.")
        if r.get("skipped"):
            lines.append(f"  Not testable: {r['skipped']} ({', '.join(r['not_testable'])}).")
        for s, v in r.get("per_session", {}).items():
            lines.append(f"  - left out `{s}`: {v['false_alarms']} false alarms in "
                         f"{v['successes']} success trials × repeats")
    return lines


def _boundary(res: Mapping[str, Any]) -> list[str]:
    sc = res["scales"]
    lines = [f"Magnitude = max(|x| / {1000 * sc['x']:g} mm, |y| / {1000 * sc['y']:g} mm, "
             f"|r| / {sc['r']:g} rad) from the failure's name; every repeat's out-of-fold "
             "records (stratified CV) pooled.", "",
             "| domain | magnitude | trials | alarmed by end | median alarm / duration | "
             "median delay after contact (s) | confident failure verdicts | uncertain | "
             "median p_failure | verdicts with p < 0.9 |", "|---" * 10 + "|"]
    for dom, r in res["domains"].items():
        for b, v in r["magnitude"].items():
            lines.append(f"| {dom} | {b} | {v['trials']} | {percent(v['alarmed_share'])} | "
                         f"{_s(v['fraction_median'])} | {_s(v['delay_contact_median'])} | "
                         f"{percent(v['confident_failure_share'])} | "
                         f"{percent(v['uncertain_share'])} | {v['p_failure_median']:.3f} | "
                         f"{percent(v['p_failure_below_0_9'])} |")
    lines += ["", "Calibration (out of fold; `calibration.png`): expected calibration error "
              "(the n-weighted mean of |mean p − share of failures| over 10 bins of p):", ""]
    for dom, r in res["domains"].items():
        cells = []
        for cp, rows in r["calibration"].items():
            n = sum(x["n"] for x in rows)
            ece = sum(x["n"] * abs(x["mean_p"] - x["failure_share"]) for x in rows) / n
            cells.append(f"{cp} {ece:.3f} (n {n})")
        lines.append(f"- {dom}: " + ", ".join(cells))
    return lines


def operator_lines(metrics: Mapping[str, Any], out: Path) -> list[str]:
    """The operator-level sections of report.md.

    Args:
        metrics: the protocols' metrics (those of the operator-level protocols are used).
        out: the report's folder, where their figures are written.
    """
    if not any(k in metrics for k in NAMES):
        return []
    lines = ["## The operator's alarm (latched: first failure verdict or anytime alarm)", "",
             "Per trial, out of fold: the checkpoint classifiers, the anytime model and its "
             "policy trained without the trial, the monitor's latching rule. Mean over "
             "repeats (worst repeat); a median counts a miss as never; 'alarmed by end' "
             "counts the trial's last verdicts (`end`).", "", *_headline(metrics), ""]
    rows = target_rows(metrics)
    if rows:
        lines += ["### Targets", "", "| target | mean | worst repeat | met (mean) | "
                  "met (worst) |", "|---|---|---|---|---|"]
        lines += [f"| {r['target']} | {percent(r['mean'])} | {percent(r['worst'])} | "
                  f"{r['met_mean']} | {r['met_worst']} |" for r in rows]
        lines.append("")
    sweep, curves = _sweep(metrics)
    if curves:
        plot_tradeoff(curves, out / "alarm_tradeoff.png")
        lines += ["### Trade-off (`alarm_tradeoff.png`)", "",
                  "A checkpoint verdict counted a failure at p_failure ≥ threshold (the "
                  "shipped rule: 0.5); the anytime alarm as its policy chose.", "", *sweep, ""]
    if "session" in metrics:
        lines += ["### Sessions", "", *_sessions(metrics["session"]), ""]
    if "boundary" in metrics:
        plot_calibration({d: r["calibration"] for d, r in metrics["boundary"]["domains"].items()},
                         out / "calibration.png")
        lines += ["### Boundary: the failures by deviation magnitude", "",
                  *_boundary(metrics["boundary"]), ""]
    return lines
