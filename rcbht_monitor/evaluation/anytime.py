"""The anytime protocol: repeated stratified 5-fold CV by trial of the prefix model and its
alarm policy, per domain (the scored trial is never in its model's training set), the contact
ceiling and the targets; :mod:`.anytime_report` writes the report.

Domains (:func:`split_domains`): when every trial comes from a HIRO dataset (``SIM_*`` /
``REAL_*`` names), SIM and REAL separately, as the HIRO results are reported; any other input
(bags, a labels file's trials of another task) is one domain. The states, the profile and the
first-contact force (``contact_force``) are the task's.

The grid and the prefix features are :mod:`rcbht_monitor.features.prefix`, the model
:mod:`rcbht_monitor.learn.prefix_model`, the policies :mod:`rcbht_monitor.learn.policy`: the
shipped contact-gated, per-state one (what the monitor runs) and, for comparison on the same
models and folds, the ungated k-of-threshold one
(:class:`~rcbht_monitor.learn.policy.AlarmPolicy`) and the shipped one without its novelty
gate."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.model_selection import StratifiedKFold

from rcbht_monitor.evaluation.formatting import finite, quantile, share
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

# the anytime targets for the HIRO domains: (text, domain, summary key, op, bound, statistic)
TARGETS = (
    ("SIM false-alarm rate = 0", "SIM", "false_alarm_rate", "<=", 0.0, "max"),
    ("REAL false-alarm rate <= 1/20", "REAL", "false_alarm_rate", "<=", 1 / 20, "max"),
    ("SIM failures alarmed before their end >= 95 %", "SIM", "alarmed_share", ">=", 0.95,
     "min"),
    ("SIM median alarm within the first half of the trial", "SIM", "fraction/median", "<=",
     0.5, "max"),
    ("SIM anytime alarms >= 90 % of the contact-alarmable failures", "SIM",
     "alarmable_share", ">=", 0.90, "min"),
    ("SIM median delay after contact of the alarmable failures <= 0.2 s", "SIM",
     "alarmable_delay_contact_median", "<=", 0.2, "max"),
    ("no alarm before first contact (SIM)", "SIM", "alarms_before_contact", "<=", 0.0, "max"),
)
STATED = (("SIM median delay after first contact (stated)", "SIM", "delay_contact/median"),
          ("REAL median delay after first contact (stated)", "REAL", "delay_contact/median"))
MIN_PER_CLASS = 2  # trials of each class a domain needs (stratified CV: two folds at least)
SINGLE_DOMAIN = "all"  # the one domain of inputs that are not all HIRO datasets (default name)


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
    out["false_alarm_rate"] = share(out["false_alarms"], len(succ))
    out["alarmed"] = sum(r["alarm"] for r in fail)
    out["alarmed_share"] = share(out["alarmed"], len(fail))
    with_contact = [r for r in fail if r["contact"] is not None]
    out["failures_with_contact"] = len(with_contact)
    pre = [r for r in with_contact if r["alarm"] and r["delay_contact"] < 0]
    out["alarms_before_contact"] = len(pre)
    able = [r for r in fail if r["alarmable"]]
    out["alarmable"] = len(able)
    out["alarmed_of_alarmable"] = sum(r["alarm"] for r in able)
    out["alarmable_share"] = share(out["alarmed_of_alarmable"], len(able))
    missed = [r.get("miss_reason") for r in able if not r["alarm"]]
    out["alarmable_missed_by_reason"] = {m: missed.count(m) for m in MISS_REASONS}
    out["alarmable_delay_contact_median"] = quantile(
        [r["delay_contact"] if r["alarm"] else math.inf for r in able], 0.5)
    for key in ("delay_start", "delay_contact", "fraction"):
        pool = with_contact if key == "delay_contact" else fail
        allv = [r[key] if r["alarm"] else math.inf for r in pool]
        hit = [r[key] for r in pool if r["alarm"]]
        out[key] = {"median": quantile(allv, 0.5), "p90": quantile(allv, 0.9),
                    "median_alarmed": quantile(hit, 0.5), "p90_alarmed": quantile(hit, 0.9)}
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
    domain's tables; the ungated policy chosen on the same out-of-fold p, for comparison.

    Args:
        tables: the domain's prefix tables.
        repeats, seed, folds, max_rows: as :func:`anytime_protocol`.
        progress: wraps the repeats for a progress bar (``tqdm``-like).
    """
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
            "median_contact_s": finite(float(np.median(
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
    and median alarm time / trial duration bound every such detector (misses count as +inf
    in the median, as in the summary).

    Args:
        tables: the prefix tables (the failures' are used).
        short: s after contact: a recording that ends within it counts as ending soon.

    Returns:
        The oracle's figures, also on the finer grids (:data:`FASTER_GRIDS`), and the
        shares of failures whose contact comes after half the trial and whose recording
        ends within ``short`` s of contact.
    """
    fail = [tb for tb in tables if tb.label == 1]
    touched = [tb for tb in fail if tb.contact is not None]
    frac = []
    for tb in fail:
        after = tb.times >= tb.contact if tb.contact is not None else np.zeros(0, bool)
        frac.append((tb.times[int(np.argmax(after))] - tb.t0) / tb.duration if after.any()
                    else math.inf)
    rate = (lambda xs: share(np.count_nonzero(xs), len(xs)))  # noqa: E731
    faster = {str(p): rate([tb.contact is not None and bool(
        (grid_times(tb.t0, tb.t_end, p) >= tb.contact).any()) for tb in fail])
        for p in FASTER_GRIDS}
    return {"oracle_alarmed_share": rate(np.isfinite(frac)) if fail else None,
            "oracle_alarmed_share_by_grid": faster,
            "oracle_fraction_median": quantile(frac, 0.5),
            "contact_after_half_share": rate([(tb.contact - tb.t0) / tb.duration > 0.5
                                              for tb in touched]),
            "end_soon_after_contact_share": rate([tb.t_end - tb.contact <= short
                                                  for tb in touched]),
            "end_soon_s": short}


def all_hiro(items: Sequence[Any]) -> bool:
    """Whether every one of ``items`` (trials or prefix tables) comes from a HIRO dataset
    (``SIM_*`` / ``REAL_*``: :func:`~rcbht_monitor.features.labels.domain_of`)."""
    return all(domain_of(x.dataset) in DOMAINS for x in items)


def split_domains(items: Sequence[Any], single: str = SINGLE_DOMAIN) -> dict[str, list]:
    """``items`` per domain, in input order: SIM and REAL when :func:`all_hiro`, else all of
    them in one domain.

    Args:
        items: trials or prefix tables (anything with a ``dataset``).
        single: the name of the one domain of items that are not all HIRO trials.
    """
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
    """Repeated stratified CV of anytime detection, per domain (:func:`split_domains`).

    Args:
        encoded_or_trials: :class:`Trial` or ``EncodedTrial`` objects (only ``.trial`` is
            used: the prefixes are re-encoded on the grid).
        repeats, seed, folds: the CV's repeats, first seed and folds.
        profile: the taxonomy profile (None: ``task``'s default).
        eval_period: the grid's period (s of message time).
        cache_dir: where the prefix tables are cached (None: not cached).
        n_jobs: processes encoding the prefixes.
        max_rows: training rows per model at the most (subsampled above).
        progress: show progress bars.
        task: the task whose states and ``contact_force`` are used (None: the default).
        domain: the name of the one domain of non-HIRO inputs.

    Returns:
        The metrics as a JSON-able dict (what
        :func:`~rcbht_monitor.evaluation.anytime_report.write_anytime_report` writes).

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
    """The :data:`TARGETS`, each with the measured value (the statistic over repeats, and the
    mean) and whether it is met; the :data:`STATED` figures beside them."""
    doms = metrics["domains"]

    def val(dom: str, key: str, stat: str) -> float | None:
        d = doms.get(dom, {}).get("summary", {}).get(key)
        return None if d is None else d[stat]

    def met(v: float | None, op: str, ref: float) -> bool | None:
        return None if v is None else (v <= ref if op == "<=" else v >= ref)

    rows = []
    for name, dom, key, op, ref, stat in TARGETS:
        v, mean = val(dom, key, stat), val(dom, key, "mean")
        rows.append({"target": name, "measured": v, "statistic": f"{stat} over repeats",
                     "met": met(v, op, ref), "mean": mean, "met_by_mean": met(mean, op, ref)})
    for name, dom, key in STATED:
        rows.append({"target": name, "measured": val(dom, key, "mean"),
                     "statistic": "mean over repeats", "met": None})
    return rows
