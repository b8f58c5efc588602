"""The anytime protocol: repeated stratified 5-fold CV by trial of the prefix model and its
alarm policy, per domain (the scored trial is never in its model's training set), the contact
ceiling, the targets, and the report.

Domains (:func:`split_domains`): when every trial comes from a HIRO dataset (``SIM_*`` /
``REAL_*`` names), SIM and REAL separately, as the HIRO results are reported; any other input
(bags, a labels file's trials of another task) is one domain. The states, the profile and the
first-contact force (``contact_force``) are the task's.

The grid and the prefix features are :mod:`rcbht_monitor.features.prefix`, the model
:mod:`rcbht_monitor.learn.prefix_model`, the policies :mod:`rcbht_monitor.learn.policy`: the
shipped contact-gated, per-state one (what the monitor runs) and, for comparison on the same
models and folds, the ungated k-of-threshold one (shipped up to bundle format
``rcbht.model/3``)."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.model_selection import StratifiedKFold

from rcbht_monitor.features.labels import DOMAINS, domain_of, label_of
from rcbht_monitor.features.prefix import (
    DEFAULT_CACHE,
    EVAL_PERIOD,
    TRAILING,
    WARMUP,
    PrefixTable,
    prefix_tables,
)
from rcbht_monitor.features.stream import grid_times
from rcbht_monitor.learn.policy import (
    FA_TOLERANCE,
    K_CHOICES,
    MARGIN_LOGIT,
    THRESHOLD_CAP,
    AlarmPolicy,
    ContactStatePolicy,
    choose_policy,
    contact_seen,
)
from rcbht_monitor.learn.prefix_model import C_REG, MAX_ROWS, PrefixModel
from rcbht_monitor.taxonomy.task import Task, load_task
from rcbht_monitor.viz.anytime import plot_alarm_curve, plot_examples

TARGETS = {"sim_false_alarm_rate": 0.0, "real_false_alarm_rate": 1 / 20,
           "sim_alarmed_share": 0.95, "sim_median_fraction": 0.5}
MIN_PER_CLASS = 2  # trials of each class a domain needs (stratified CV: two folds at least)
SINGLE_DOMAIN = "all"  # the one domain of inputs that are not all HIRO datasets (default name)


def _finite(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def _q(v: Sequence[float], q: float) -> float | None:
    """Quantile with misses as +inf (None when it lands on a miss or there is no value)."""
    if not len(v):
        return None
    big = 1e300  # a miss, finite: inf would turn "lands exactly next to a miss" into nan
    x = float(np.quantile(np.minimum(np.asarray(v, float), big), q))
    return None if x >= big / 10 else x


Policy = AlarmPolicy | ContactStatePolicy


def _first_alarm(tb: PrefixTable, p: np.ndarray, policy: Policy) -> int | None:
    if isinstance(policy, ContactStatePolicy):
        return policy.first_alarm_table(tb, p)
    return policy.first_alarm(p)


def _trial_result(tb: PrefixTable, p: np.ndarray, policy: Policy) -> dict:
    return _result_at(tb, _first_alarm(tb, p, policy), policy.to_dict())


def _swept(policy: ContactStatePolicy, thr: float) -> ContactStatePolicy:
    """The policy with one threshold ``thr`` for every state (the trade-off sweep; its k
    and novelty gate kept)."""
    return replace(policy, first=thr, later=thr)


def _result_at(tb: PrefixTable, j: int | None, policy: dict) -> dict:
    """One trial's anytime result when it alarms at grid index ``j`` (None: never)."""
    t_alarm = float(tb.times[j]) if j is not None else None
    out = {"trial": tb.trial_id, "label": tb.label, "duration": tb.duration,
           "contact": None if tb.contact is None else tb.contact - tb.t0,
           "alarm": t_alarm is not None, "policy": policy,
           "alarmable": alarmable(tb)}
    if t_alarm is not None:
        out["delay_start"] = t_alarm - tb.t0
        out["delay_contact"] = None if tb.contact is None else t_alarm - tb.contact
        out["fraction"] = (t_alarm - tb.t0) / tb.duration
    return out


def alarmable(tb: PrefixTable) -> bool:
    """A failure the contact oracle catches: it has a grid evaluation at or after its first
    contact (the most a detector that waits for contact can alarm)."""
    return tb.label == 1 and tb.contact is not None and bool((tb.times >= tb.contact).any())


MISS_REASONS = ("novelty gate", "first state", "later states only")


def miss_reason(tb: PrefixTable, alarmed_without_gate: bool) -> str:
    """Why a contact-alarmable failure never alarmed: the novelty gate blocked the alarm the
    policy would raise without it; else it had evaluations after contact in the task's first
    state (below that state's threshold, or not ``k`` in a row); else all of them came in
    later states (below the later states' threshold)."""
    if alarmed_without_gate:
        return MISS_REASONS[0]
    after = contact_seen(tb.times, tb.contact)
    return MISS_REASONS[1] if bool((np.asarray(tb.state)[after] == 0).any()) else MISS_REASONS[2]


def _summary(results: list[dict]) -> dict:
    succ = [r for r in results if r["label"] == 0]
    fail = [r for r in results if r["label"] == 1]
    out: dict[str, Any] = {"successes": len(succ), "failures": len(fail)}
    out["false_alarms"] = sum(r["alarm"] for r in succ)
    out["false_alarm_rate"] = out["false_alarms"] / len(succ) if succ else None
    out["alarmed"] = sum(r["alarm"] for r in fail)
    out["alarmed_share"] = out["alarmed"] / len(fail) if fail else None
    with_contact = [r for r in fail if r["contact"] is not None]
    out["failures_with_contact"] = len(with_contact)
    pre = [r for r in with_contact if r["alarm"] and r["delay_contact"] < 0]
    out["alarms_before_contact"] = len(pre)
    able = [r for r in fail if r["alarmable"]]
    out["alarmable"] = len(able)
    out["alarmed_of_alarmable"] = sum(r["alarm"] for r in able)
    out["alarmable_share"] = out["alarmed_of_alarmable"] / len(able) if able else None
    missed = [r.get("miss_reason") for r in able if not r["alarm"]]
    out["alarmable_missed_by_reason"] = {m: missed.count(m) for m in MISS_REASONS}
    out["alarmable_delay_contact_median"] = _q(
        [r["delay_contact"] if r["alarm"] else math.inf for r in able], 0.5)
    for key in ("delay_start", "delay_contact", "fraction"):
        pool = with_contact if key == "delay_contact" else fail
        allv = [r[key] if r["alarm"] else math.inf for r in pool]
        hit = [r[key] for r in pool if r["alarm"]]
        out[key] = {"median": _q(allv, 0.5), "p90": _q(allv, 0.9),
                    "median_alarmed": _q(hit, 0.5), "p90_alarmed": _q(hit, 0.9)}
    return out


def _curve(fold_items: list[tuple[PrefixTable, np.ndarray, ContactStatePolicy]],
           thresholds: np.ndarray) -> list[dict]:
    """The summary figures with the threshold of every state swept (each fold keeps its
    model, its k and the contact gate)."""
    out = []
    for thr in thresholds:
        res = [_trial_result(tb, p, _swept(pol, float(thr))) for tb, p, pol in fold_items]
        s = _summary(res)
        out.append({"threshold": float(thr), "false_alarm_rate": s["false_alarm_rate"],
                    "alarmed_share": s["alarmed_share"],
                    "median_delay_start": s["delay_start"]["median"],
                    "median_delay_contact": s["delay_contact"]["median"],
                    "median_fraction": s["fraction"]["median"]})
    return out


def _pick_examples(tables: Sequence[PrefixTable]) -> list[int]:
    succ = [i for i, tb in enumerate(tables) if tb.label == 0]
    fail = [i for i, tb in enumerate(tables) if tb.label == 1]
    pick = [succ[int(j)] for j in np.linspace(0, len(succ) - 1, min(2, len(succ))).round()]
    pick += [fail[int(j)] for j in np.linspace(0, len(fail) - 1, min(3, len(fail))).round()]
    return list(dict.fromkeys(pick))


def _agg(runs: list[dict], key: Sequence[str]) -> dict:
    vals = []
    for r in runs:
        v: Any = r
        for k in key:
            v = v[k] if v is not None else None
        vals.append(np.nan if v is None else v)
    v = np.array(vals, float)
    ok = v[np.isfinite(v)]
    return {"mean": float(ok.mean()) if len(ok) else None,
            "min": float(ok.min()) if len(ok) else None,
            "max": float(ok.max()) if len(ok) else None, "undefined": int((~np.isfinite(v)).sum()),
            "values": [None if not np.isfinite(x) else float(x) for x in v]}


def domain_protocol(tables: Sequence[PrefixTable], repeats: int, seed: int = 0,
                    folds: int = 5, max_rows: int = MAX_ROWS,
                    progress: Callable = lambda it, **kw: it) -> dict:
    """Repeated stratified k-fold CV of the prefix model + its (contact-gated) policy on one
    domain's tables; the ungated policy chosen on the same out-of-fold p, for comparison."""
    tables = list(tables)
    y = np.array([tb.label for tb in tables])
    k = min(folds, int(np.bincount(y, minlength=2).min()))
    if k < 2:
        return {"skipped": f"needs 2 trials of each class, got {np.bincount(y, minlength=2)}"}
    thresholds = np.unique(np.concatenate([np.linspace(0.5, 0.95, 10),
                                           [0.97, 0.98, 0.99, 0.995, 0.999, 0.9999,
                                            0.99999, THRESHOLD_CAP]]))
    runs, curves, per_trial, policies, fit_s = [], [], [], [], []
    ungated_runs, ungated_policies, no_gate_runs = [], [], []
    examples: dict[str, dict] = {}
    ex_idx = _pick_examples(tables)
    for r in progress(range(repeats), desc="repeats", unit="rep"):
        items: list[tuple[PrefixTable, np.ndarray, ContactStatePolicy] | None] = \
            [None] * len(tables)
        ungated: list[dict | None] = [None] * len(tables)
        no_gate: list[dict | None] = [None] * len(tables)
        kf = StratifiedKFold(k, shuffle=True, random_state=seed + r)
        for tr, te in kf.split(np.zeros(len(y)), y):
            t_fit = time.perf_counter()
            model = PrefixModel(seed + r, max_rows).fit([tables[i] for i in tr])
            fit_s.append(time.perf_counter() - t_fit)
            policies.append({**model.policy.to_dict(), "candidates": model.policy_candidates_})
            alt = ungated_policy([tables[i] for i in tr], model.oof_p_)
            ungated_policies.append(alt.to_dict())
            for i in te:
                items[i] = (tables[i], model.p_table(tables[i]), model.policy)
                ungated[i] = _trial_result(tables[i], items[i][1], alt)
                no_gate[i] = _trial_result(tables[i], items[i][1],
                                           replace(model.policy, novelty_gate=None))
        res = [_trial_result(*it) for it in items]
        for j, tb in enumerate(tables):  # every variant's summary counts its misses by reason
            for results, gated in ((res, True), (no_gate, False), (ungated, False)):
                x = results[j]
                if x["alarmable"] and not x["alarm"]:
                    x["miss_reason"] = miss_reason(tb, gated and no_gate[j]["alarm"])
        runs.append(_summary(res))
        ungated_runs.append(_summary(ungated))
        no_gate_runs.append(_summary(no_gate))
        per_trial.append(res)
        curves.append(_curve(items, thresholds))
        if r == 0:
            for i in ex_idx:
                tb, p, pol = items[i]
                examples[tb.trial_id] = {
                    "label": tb.label, "t": (tb.times - tb.t0).round(4).tolist(),
                    "p": p.round(5).tolist(), "threshold": pol.first,
                    "threshold_later": pol.later, "k": pol.k,
                    "alarm": next((x["delay_start"] for x in res if x["trial"] == tb.trial_id
                                   and x["alarm"]), None),
                    "contact": None if tb.contact is None else tb.contact - tb.t0,
                    "states": [(n, s - tb.t0) for n, s in tb.state_starts]}
    curve = []
    for j, thr in enumerate(thresholds):
        row = {"threshold": float(thr)}
        for key in curves[0][0]:
            if key != "threshold":
                row[key] = _agg([c[j] for c in curves], [key])["mean"]
        curve.append(row)
    keys = [("false_alarm_rate",), ("alarmed_share",), ("alarms_before_contact",),
            ("alarmable_share",), ("alarmable_delay_contact_median",),
            ("delay_start", "median"), ("delay_start", "p90"), ("delay_contact", "median"),
            ("delay_contact", "p90"), ("fraction", "median"), ("fraction", "p90"),
            ("delay_start", "median_alarmed"), ("delay_contact", "median_alarmed"),
            ("fraction", "median_alarmed"),
            *(("alarmable_missed_by_reason", m) for m in MISS_REASONS)]
    missed = sorted({x["trial"] for res in per_trial for x in res if x["label"] == 1
                     and not x["alarm"]})
    false_alarms = sorted({x["trial"] for res in per_trial for x in res
                           if x["label"] == 0 and x["alarm"]})
    return {"trials": len(tables), "successes": int((y == 0).sum()),
            "failures": int(y.sum()), "folds": k, "repeats": repeats,
            "prefixes": int(sum(len(tb.times) for tb in tables)),
            "failures_without_contact": sum(tb.contact is None for tb in tables if tb.label),
            "failures_scored_after_contact": sum(
                tb.contact is not None and bool((tb.times >= tb.contact).any())
                for tb in tables if tb.label),
            "contact_ceiling": contact_ceiling(tables),
            "median_contact_s": _finite(float(np.median(
                [tb.contact - tb.t0 for tb in tables if tb.contact is not None]))) if any(
                tb.contact is not None for tb in tables) else None,
            "median_duration_s": {c: float(np.median([tb.duration for tb in tables
                                                      if tb.label == lab]))
                                  for c, lab in (("success", 0), ("failure", 1))},
            "summary": {"/".join(kk): _agg(runs, kk) for kk in keys},
            "runs": runs, "curve": curve, "policies": policies, "examples": examples,
            "ungated_policy": {"summary": {"/".join(kk): _agg(ungated_runs, kk) for kk in keys},
                               "runs": ungated_runs, "policies": ungated_policies},
            "no_novelty_gate": {"summary": {"/".join(kk): _agg(no_gate_runs, kk)
                                            for kk in keys}, "runs": no_gate_runs},
            "missed_failures": missed, "false_alarm_trials": false_alarms,
            "fit_seconds_mean": float(np.mean(fit_s))}


def ungated_policy(tables: Sequence[PrefixTable], oof_p: Sequence[np.ndarray]) -> AlarmPolicy:
    """The ungated k-of-threshold policy chosen on the training tables' out-of-fold p."""
    return choose_policy([p for p, tb in zip(oof_p, tables) if tb.label == 0],
                         [p for p, tb in zip(oof_p, tables) if tb.label == 1],
                         [tb.times for tb in tables if tb.label == 1])[0]


FASTER_GRIDS = (0.1, 0.05, 0.02)  # s: the contact ceiling on a grid this fine


def contact_ceiling(tables: Sequence[PrefixTable], short: float = 0.3) -> dict:
    """What an alarm that waits for evidence of contact can reach on the failure trials: an
    oracle alarming at the first grid evaluation at or after first contact. Its alarmed share
    and median alarm time / trial duration bound every such detector; also the share of
    failures whose contact comes after half the trial and whose recording ends within
    ``short`` s of contact (misses count as +inf in the median, as in the summary)."""
    fail = [tb for tb in tables if tb.label == 1]
    touched = [tb for tb in fail if tb.contact is not None]
    frac = []
    for tb in fail:
        after = tb.times >= tb.contact if tb.contact is not None else np.zeros(0, bool)
        frac.append((tb.times[int(np.argmax(after))] - tb.t0) / tb.duration if after.any()
                    else math.inf)
    share = (lambda xs: float(np.mean(xs)) if len(xs) else None)  # noqa: E731
    faster = {str(p): share([tb.contact is not None and bool(
        (grid_times(tb.t0, tb.t_end, p) >= tb.contact).any()) for tb in fail])
        for p in FASTER_GRIDS}
    return {"oracle_alarmed_share": share(np.isfinite(frac)) if fail else None,
            "oracle_alarmed_share_by_grid": faster,
            "oracle_fraction_median": _q(frac, 0.5),
            "contact_after_half_share": share([(tb.contact - tb.t0) / tb.duration > 0.5
                                               for tb in touched]),
            "end_soon_after_contact_share": share([tb.t_end - tb.contact <= short
                                                   for tb in touched]),
            "end_soon_s": short}


def all_hiro(items: Sequence[Any]) -> bool:
    """Whether every one of ``items`` (trials or prefix tables) comes from a HIRO dataset
    (``SIM_*`` / ``REAL_*``: :func:`~rcbht_monitor.features.labels.domain_of`)."""
    return all(domain_of(x.dataset) in DOMAINS for x in items)


def split_domains(items: Sequence[Any], single: str = SINGLE_DOMAIN) -> dict[str, list]:
    """``items`` (trials or prefix tables: anything with a ``dataset``) per domain, in input
    order: SIM and REAL when :func:`all_hiro`, else all of them in one domain named
    ``single``."""
    if not all_hiro(items):
        return {single: list(items)} if items else {}
    out: dict[str, list] = {}
    for x in items:
        out.setdefault(domain_of(x.dataset), []).append(x)
    return out


def check_classes(domains: dict[str, Sequence[Any]]) -> None:
    """Refuse a domain with fewer than :data:`MIN_PER_CLASS` success or failure trials
    (``Trial`` objects).

    Raises:
        ValueError: naming the domain, its counts and what is needed.
    """
    for dom, trials in sorted(domains.items()):
        y = [label_of(t) for t in trials]
        succ, fail = y.count(0), y.count(1)
        if min(succ, fail) < MIN_PER_CLASS:
            raise ValueError(
                f"--protocol anytime needs at least {MIN_PER_CLASS} success and "
                f"{MIN_PER_CLASS} failure trials per domain (stratified CV by trial); domain "
                f"{dom} has {succ} success and {fail} failure trials: label or add more"
                + (" (or leave that domain's datasets out)" if dom in DOMAINS else ""))


def _contact_advice(contact_force: float) -> str:
    return (f"a failure trains the model from its first contact on (|F| off its start level "
            f"by more than the task's contact_force, {contact_force:g} N) with a grid "
            "evaluation at or after it: add such failures or lower contact_force")


def check_contacts(domains: dict[str, Sequence[PrefixTable]], contact_force: float) -> None:
    """Refuse a domain with fewer than :data:`MIN_PER_CLASS` failures the prefix model can
    learn from (:func:`alarmable`: a grid evaluation at or after first contact).

    Raises:
        ValueError: naming the domain, its count and the task's ``contact_force``.
    """
    for dom, tables in sorted(domains.items()):
        fail = [tb for tb in tables if tb.label == 1]
        able = sum(alarmable(tb) for tb in fail)
        if able < MIN_PER_CLASS:
            raise ValueError(
                f"--protocol anytime needs at least {MIN_PER_CLASS} failure trials per domain "
                f"with a contact; domain {dom} has {able} of {len(fail)}; "
                + _contact_advice(contact_force))


def anytime_protocol(encoded_or_trials: Sequence[Any], repeats: int = 3, seed: int = 0,
                     profile: str | None = None, eval_period: float = EVAL_PERIOD,
                     cache_dir: str | Path | None = DEFAULT_CACHE, n_jobs: int = 2,
                     folds: int = 5, max_rows: int = MAX_ROWS, progress: bool = False,
                     task: Task | str | Path | None = None,
                     domain: str = SINGLE_DOMAIN) -> dict:
    """Repeated stratified CV of anytime detection, per domain (:func:`split_domains`; the
    one domain of non-HIRO inputs is named ``domain``).

    ``encoded_or_trials``: :class:`Trial` or ``EncodedTrial`` objects (only ``.trial`` is
    used; the prefixes are re-encoded on the grid with ``task``'s ``profile`` (None: its
    default) and ``contact_force``, cached in ``cache_dir``). Returns a JSON-able dict (see
    :func:`write_anytime_report`).

    Raises:
        ValueError: a domain with too few trials of a class (:func:`check_classes`) or too few
            failures with a contact (:func:`check_contacts`).
    """
    from tqdm import tqdm

    from rcbht_monitor.taxonomy import load_config

    task = load_task(task)
    profile = load_config(profile, task).profile.name
    trials = [getattr(x, "trial", x) for x in encoded_or_trials]
    check_classes(split_domains(trials, domain))
    t_start = time.perf_counter()
    tables = prefix_tables(trials, profile, eval_period, cache_dir, n_jobs, progress, task)
    t_tables = time.perf_counter() - t_start
    domains = split_domains(tables, domain)
    check_contacts(domains, task.contact_force)

    def bar(it, **kw):
        return tqdm(it, disable=not progress, **kw)

    out: dict[str, Any] = {"protocol": "anytime", "profile": profile, "seed": seed,
                           "task": task.name, "states": list(task.states),
                           "repeats": repeats, "eval_period": eval_period, "warmup": WARMUP,
                           "trailing_window": TRAILING,
                           "contact_threshold_n": task.contact_force,
                           "k_choices": list(K_CHOICES), "margin_logit": MARGIN_LOGIT,
                           "fa_tolerance": FA_TOLERANCE, "c_reg": C_REG,
                           "max_rows": max_rows, "domains": {}}
    for dom, items in sorted(domains.items()):
        t0 = time.perf_counter()
        try:
            out["domains"][dom] = domain_protocol(items, repeats, seed, folds, max_rows, bar)
        except ValueError as e:  # a (training) fold without a failure after contact
            raise ValueError(f"--protocol anytime, domain {dom}: {e} in a training fold; "
                             + _contact_advice(task.contact_force)) from e
        out["domains"][dom]["seconds"] = time.perf_counter() - t0
    out["timing"] = {"prefix_tables_s": t_tables, "total_s": time.perf_counter() - t_start}
    # the targets are stated for the HIRO domains; other inputs have none
    out["targets"] = targets(out) if all_hiro(tables) else []
    return out


def targets(metrics: dict) -> list[dict]:
    """The issue's targets, each with the measured value (mean over repeats) and met/not."""
    doms = metrics["domains"]
    rows = []

    def val(dom: str, key: str, stat: str = "mean", part: str | None = None):
        res = doms.get(dom, {})
        d = (res.get(part, {}) if part else res).get("summary", {}).get(key)
        return None if d is None else d[stat]

    def add(name: str, dom: str, key: str, op: str, ref: float, stat: str = "max",
            part: str | None = None) -> None:
        v = val(dom, key, stat, part)
        ok = None if v is None else (v <= ref if op == "<=" else v >= ref)
        mean = val(dom, key, "mean", part)
        ok_mean = None if mean is None else (mean <= ref if op == "<=" else mean >= ref)
        rows.append({"target": name, "measured": v, "statistic": f"{stat} over repeats",
                     "met": ok, "mean": mean, "met_by_mean": ok_mean})

    add("SIM false-alarm rate = 0", "SIM", "false_alarm_rate", "<=", 0.0)
    add("REAL false-alarm rate <= 1/20", "REAL", "false_alarm_rate", "<=", 1 / 20)
    add("SIM failures alarmed before their end >= 95 %", "SIM", "alarmed_share", ">=", 0.95,
        "min")
    add("SIM median alarm within the first half of the trial", "SIM", "fraction/median", "<=",
        0.5)
    add("SIM anytime alarms >= 90 % of the contact-alarmable failures", "SIM",
        "alarmable_share", ">=", 0.90, "min")
    add("SIM median delay after contact of the alarmable failures <= 0.2 s", "SIM",
        "alarmable_delay_contact_median", "<=", 0.2)
    add("no alarm before first contact (SIM)", "SIM", "alarms_before_contact", "<=", 0.0)
    rows.append({"target": "SIM median delay after first contact (stated)",
                 "measured": val("SIM", "delay_contact/median"), "statistic": "mean over "
                 "repeats", "met": None})
    rows.append({"target": "REAL median delay after first contact (stated)",
                 "measured": val("REAL", "delay_contact/median"), "statistic": "mean over "
                 "repeats", "met": None})
    return rows



def _comparison_rows(metrics: dict, doms: Sequence[str], rows: Sequence[tuple],
                     part: str) -> list[str]:
    """Table rows of a comparison policy's summary (``part`` of each domain's metrics)."""
    lines = []
    for key, name, pct, unit in rows:
        cells = []
        for d in doms:
            s = metrics["domains"][d][part]["summary"][key]
            txt = f"{_fmt(s['mean'], pct, unit)} [{_fmt(s['min'], pct)}, {_fmt(s['max'], pct)}]"
            if s["undefined"]:
                txt += f" (n/a in {s['undefined']} repeats)"
            cells.append(txt)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines

def _fmt(v, pct: bool = False, unit: str = "") -> str:
    if v is None:
        return "n/a"
    return f"{100 * v:.1f} %" if pct else f"{v:.2f}{unit}"


def _clean(o):
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


def write_anytime_report(metrics: dict, out_dir: str | Path) -> Path:
    """Write ``anytime.md``, ``anytime.json``, ``anytime_curve.png`` and one
    ``anytime_examples_<DOMAIN>.png`` per domain; returns the path of ``anytime.md``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics = _clean(metrics)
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
        mean = f"mean {_fmt(t['mean'])}, " if t.get("mean") is not None else ""
        lines.append(f"| {t['target']} | {mean}{t['statistic']} {_fmt(t['measured'])} | "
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
             "/ duration", lambda r: _fmt(r["contact_ceiling"]["oracle_fraction_median"])),
            ("contact ceiling on a 0.1 / 0.05 / 0.02 s grid (share of failures with an "
             "evaluation at/after contact)", lambda r: " / ".join(
                 _fmt(r["contact_ceiling"]["oracle_alarmed_share_by_grid"][str(p)], True)
                 for p in FASTER_GRIDS)),
            ("failures whose contact comes after half the trial",
             lambda r: _fmt(r["contact_ceiling"]["contact_after_half_share"], True)),
            ("failures whose recording ends within 0.3 s of contact",
             lambda r: _fmt(r["contact_ceiling"]["end_soon_after_contact_share"], True)),
            ("median duration success / failure", lambda r: "{:.1f} s / {:.1f} s".format(
                r["median_duration_s"]["success"], r["median_duration_s"]["failure"])),
            ("median first contact", lambda r: _fmt(r["median_contact_s"], unit=" s"))]
    for name, fn in info:
        lines.append(f"| {name} | " + " | ".join(fn(metrics["domains"][d]) for d in doms) + " |")
    for key, name, pct, unit in rows:
        cells = []
        for d in doms:
            s = metrics["domains"][d]["summary"][key]
            txt = f"{_fmt(s['mean'], pct, unit)} [{_fmt(s['min'], pct)}, {_fmt(s['max'], pct)}]"
            if s["undefined"]:
                txt += f" (n/a in {s['undefined']} repeats)"
            cells.append(txt)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append("| contact-alarmable failures missed, per repeat: blocked by the novelty gate / "
                 "after contact in the first state / after contact in later states only | "
                 + " | ".join(" / ".join(
                     _fmt(metrics["domains"][d]["summary"][f"alarmable_missed_by_reason/{m}"]
                          ["mean"]) for m in MISS_REASONS) for d in doms) + " |")
    lines += ["", "## For comparison: without the novelty gate", "",
              "The same models, folds and policies, the novelty gate left out (the policy of "
              "bundle format rcbht.model/4).", "",
              "| | " + " | ".join(doms) + " |", "|---" * (len(doms) + 1) + "|"]
    lines += _comparison_rows(metrics, doms, rows[:5], "no_novelty_gate")
    lines += ["", "## For comparison: the ungated policy", "",
              "The same models and folds; alarm at k consecutive evaluations >= one "
              "threshold, contact or not (shipped up to bundle format rcbht.model/3), chosen "
              "on the same out-of-fold p: per k the smallest threshold with at most "
              f"floor({metrics.get('fa_tolerance', 0):.3g} n) false alarms on the n training "
              f"successes, + {metrics['margin_logit']} in logit.", "",
              "| | " + " | ".join(doms) + " |", "|---" * (len(doms) + 1) + "|"]
    lines += _comparison_rows(metrics, doms, rows[:5], "ungated_policy")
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
    """Run :func:`anytime_protocol` on ``trials`` (loaded as every protocol loads its inputs:
    ``rcbht evaluate``; on the grid of ``eval_period``, with ``task``), write the report to
    ``out``; returns the metrics (what ``rcbht evaluate --protocol anytime`` calls).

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
