"""``rcbht evaluate`` output: report.md, metrics.json and learning-curve PNGs."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from rcbht_monitor.evaluation.operator_report import operator_lines
from rcbht_monitor.evaluation.protocols import THESIS
from rcbht_monitor.viz.report import plot_curves

METRICS = ("accuracy", "balanced_accuracy", "success_recall", "failure_recall")
HEAD = "| method | accuracy | balanced acc. | success recall | failure recall |"


def _pct(m: dict) -> str:
    if m["n"] == 1:
        return f"{100 * m['mean']:.2f}"
    return f"{100 * m['mean']:.2f} ± {100 * m['sd']:.2f} (worst {100 * m['worst']:.2f})"


def _table(rows: dict[str, dict]) -> list[str]:
    out = [HEAD, "|---|---|---|---|---|"]
    for name, m in rows.items():
        out.append(f"| {name} | " + " | ".join(_pct(m[k]) for k in METRICS) + " |")
    return out


def _slug(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_")


def _smallest_size(res: dict, level: float) -> int | None:
    mean = np.nanmean(np.array(res["curves"]["RT"], float), 0)
    ok = [n for n, m in zip(res["sizes"], mean) if m >= level]
    return ok[0] if ok else None


def _thesis_section(res: dict, out: Path) -> list[str]:
    lines = ["## Thesis protocol (SIM, fixed stratified 50/50 split)", "",
             f"{res['repetitions']} repetitions of PT (nested training sets grown along one "
             "random 1:4 order) and RT (an independent 1:4 draw at every size); hyper-parameters "
             "by inner CV on the training half only.", ""]
    for name, r in res["tasks"].items():
        png = f"curve_{_slug(name)}.png"
        plot_curves(name, r, out / png)
        c = {m: np.array(r["curves"][m], float) for m in ("PT", "RT")}
        lines += [f"### {name}", "", f"train half {r['train']} trials, test half {r['test']} "
                  f"({r['test_successes']} successes); always-failure baseline "
                  f"{100 * r['majority_test_accuracy']:.2f} %; SVM {r['params']}", "",
                  f"![{name}]({png})", "",
                  "| training trials | PT mean | PT worst | RT mean | RT worst |",
                  "|---|---|---|---|---|"]
        for j, n in enumerate(r["sizes"]):
            lines.append(f"| {n} | {100 * np.nanmean(c['PT'][:, j]):.2f} | "
                         f"{100 * np.nanmin(c['PT'][:, j]):.2f} | "
                         f"{100 * np.nanmean(c['RT'][:, j]):.2f} | "
                         f"{100 * np.nanmin(c['RT'][:, j]):.2f} |")
        need = _smallest_size(r, 0.99)
        lines += ["", f"Smallest RT training set with mean accuracy ≥ 99 %: "
                  f"{need if need else 'not reached'}.", ""]
        for method, m in r.get("full_half", {}).items():
            lines += [f"Whole training half, {method}:", "", *_table({method: m}), ""]
    return lines


def _cv_section(res: dict) -> list[str]:
    lines = ["## Repeated stratified 5-fold CV", "",
             f"{res['repeats']} repeats; every figure is mean ± sd over repeats (worst repeat); "
             "the HLB rule is deterministic (one figure).", ""]
    for dom, cps in res["domains"].items():
        for cp, r in cps.items():
            lines += [f"### {dom}: {cp} ({r['n']} trials, {r['failures']} failures)", "",
                      *_table(r["rows"]), ""]
    return lines


def _pattern_section(p: dict) -> list[str]:
    if not p:
        return []
    a = p["accuracy"]
    lines = ["## Failure characterisation (deviation sign pattern from Approach)", "",
             f"Repeated 5-fold CV ({a['n']} repeats) on the named SIM failures: accuracy "
             f"**{100 * a['mean']:.1f} ± {100 * a['sd']:.1f} %** (worst {100 * a['worst']:.1f} %); "
             f"a rule-based characterisation of this data reached "
             f"{100 * THESIS['pattern_rule_based']:.0f} %.", "",
             "| pattern | trials | accuracy |", "|---|---|---|"]
    for c in p["classes"]:
        lines.append(f"| `{c or 'XX'}` | {p['counts'][c]} | "
                     f"{100 * p['per_class_accuracy'][c]:.1f} % |")
    labels = [c or "XX" for c in p["classes"]]
    lines += ["", "Confusion matrix (rows: true, columns: predicted; summed over repeats):", "",
              "| | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|"]
    for lab, row in zip(labels, p["confusion"]):
        lines.append(f"| **{lab}** | " + " | ".join(str(v) for v in row) + " |")
    return lines + [""]


def _headline(metrics: dict) -> list[str]:
    if "cv" not in metrics and "thesis" not in metrics:
        return []
    lines = ["## Headline figures next to the thesis", "",
             "| figure | thesis | here |", "|---|---|---|"]
    cv = metrics.get("cv", {}).get("domains", {})
    sim = cv.get("SIM", {})
    first = next(iter(sim), "end")  # the task's first state: the thesis's early checkpoint
    if first != "end":
        m = sim[first]["rows"]["rcbht svm"]
        lines += [f"| early (Approach) accuracy, SIM | {100 * THESIS['early_accuracy']:.2f} | "
                  f"{_pct(m['accuracy'])} |",
                  f"| early balanced accuracy, SIM | {100 * THESIS['early_balanced']:.1f} | "
                  f"{_pct(m['balanced_accuracy'])} |",
                  f"| early success recall, SIM | {100 * THESIS['early_success_recall']:.1f} | "
                  f"{_pct(m['success_recall'])} |",
                  f"| early failure recall, SIM | — | {_pct(m['failure_recall'])} |"]
    if "end" in sim:
        m = sim["end"]["rows"]["rcbht svm"]
        lines.append(f"| late (whole trial) accuracy, SIM | {100 * THESIS['late_accuracy']:.2f} "
                     f"(worst {100 * THESIS['late_worst']:.2f}) | {_pct(m['accuracy'])} |")
    th = metrics.get("thesis", {}).get("tasks", {})
    for name, r in th.items():
        if name.startswith("late (whole trial, per"):
            need = _smallest_size(r, 0.99)
            lines.append(f"| training trials for 99 % late accuracy (RT mean) | "
                         f"{THESIS['late_99_needs']} | {need} |")
    for cp, when in ((first, "early"), ("end", "late")):
        real = cv.get("REAL", {}).get(cp)
        if real:
            lines.append(f"| REAL {when} balanced accuracy (CV) | — | "
                         f"{_pct(real['rows']['rcbht svm']['balanced_accuracy'])} |")
    pat = metrics.get("cv", {}).get("failure_pattern")
    if pat:
        lines.append(f"| failure pattern accuracy | {100 * THESIS['pattern_rule_based']:.0f} "
                     f"(rule-based) | {_pct(pat['accuracy'])} |")
    return lines + [""]


def write_report(metrics: dict, out: str | Path, command: str) -> Path:
    """Write report.md, metrics.json and the PNGs.

    Args:
        metrics: the protocols' metrics (``rcbht evaluate``).
        out: the folder (created).
        command: the command that made them, quoted in the report.

    Returns:
        The path of report.md.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    info = metrics["data"]
    lines = ["# rcbht_monitor evaluation", "",
             f"Command: `{command}`", "",
             f"Data: {info['trials']} trials "
             f"({', '.join(f'{k}: {v}' for k, v in info['datasets'].items())}); taxonomy "
             f"profile `{info['profile']}`; seed {info['seed']}.", ""]
    lines += _headline(metrics)
    lines += operator_lines(metrics, out)
    if "cv" in metrics:
        lines += _cv_section(metrics["cv"]) + _pattern_section(metrics["cv"]["failure_pattern"])
    if "thesis" in metrics:
        lines += _thesis_section(metrics["thesis"], out)
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
