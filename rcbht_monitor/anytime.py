"""Anytime failure detection: train the prefix model and its alarm policy, and evaluate them.

ROS-free; the grid, the prefix features and the shipped scorer are in
:mod:`rcbht_monitor.prefix` (numpy only), the training here uses scikit-learn. Online, the
node evaluates at ``g_j`` once a sample with ``t >= g_j`` arrives (:class:`AnytimeMonitor`
is that rule, ready to wrap).

**Labelling** (:class:`PrefixModel`). Every prefix of a success trial is a success. A prefix
of a failure trial is a failure from the trial's *first contact* on (:func:`first_contact`:
the first sample, after the warm-up, where the 50 ms causal moving mean of ``|F|`` differs by
more than ``contact_n`` = 2 N from its median over the first 0.5 s); its prefixes before
contact are left out of training. Before contact the part is still in free motion and the
force signal of a failing trial is physically the same as that of a succeeding one: labelling
those prefixes "failure" would only teach the model recording differences between the
datasets (start transient, sensor offset) and make it alarm on successes that share them.
A failure with no contact at all contributes nothing. (2 N: the SIM approach drifts by less
than 0.3 N, the REAL one by up to 1.7 N before contact, and contact forces reach 10-60 N.)

**Model.** Standardised features, a class-balanced L2 logistic regression, and a Platt
sigmoid (class-balanced) fitted on out-of-fold decision values of an inner 3-fold split *by
trial* of the training trials, so ``p_failure`` is calibrated on prefixes of trials the
scoring model did not see. The training rows are subsampled to at most ``max_rows``
(stratified by trial, deterministic with the seed).

**Alarm policy** (:class:`AlarmPolicy`): alarm when ``p_failure >= threshold`` for ``k``
consecutive grid evaluations; at most one alarm per trial. The defaults are chosen on the
training trials only, from the same out-of-fold ``p_failure`` sequences: for each ``k`` in
``K_CHOICES`` the threshold is the smallest that gives at most ``floor(FA_TOLERANCE * n)``
false alarms on the ``n`` training successes (default ``FA_TOLERANCE`` = 0: none), plus a
margin of ``MARGIN_LOGIT`` in logit space (floor 0.5, cap 1 - 1e-6); then the ``k`` that
alarms most training failures, ties broken by the earlier median alarm, then the smaller k.
One atypical training success (the 2012 SIM success, rotation at 2.65 s instead of 3.77 s)
pins the SIM threshold near the cap in most folds, so about half of the SIM failures are
never alarmed; ``FA_TOLERANCE = 1/20`` (1 of the 24-27 training successes of a fold may
alarm) alarms ~15 % more SIM failures at ~3 % more false alarms (figures in the report).

**Protocol** (:func:`anytime_protocol`): repeated stratified 5-fold CV by trial, on SIM and
on REAL separately; the scored trial is never in its model's training set.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import StratifiedKFold
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler

from .prefix import (
    CONTACT_N,
    DEFAULT_CACHE,
    EVAL_PERIOD,
    FEATURES_VERSION,
    TRAILING,
    WARMUP,
    AlarmPolicy,
    PrefixScorer,
    PrefixTable,
    _ns,
    prefix_tables,
)
from .scoring import LogisticScorer, Platt
from .taxonomy.config import TaxonomyConfig, load_config
from .taxonomy.encoder import Encoder, Encoding

K_CHOICES = (1, 2, 3, 5)
MARGIN_LOGIT = 0.5
THRESHOLD_CAP = 1 - 1e-6
FA_TOLERANCE = 0.0  # 1 / 20: more failures alarmed, more false alarms (docstring)
MAX_ROWS = 20000
INNER_FOLDS = 3
C_REG = 0.01  # chosen among 0.001 / 0.01 / 0.1 on one CV repeat of the dev data
TARGETS = {"sim_false_alarm_rate": 0.0, "real_false_alarm_rate": 1 / 20,
           "sim_alarmed_share": 0.95, "sim_median_fraction": 0.5}


def _run_stat(p: np.ndarray, k: int) -> float:
    """max over windows of k consecutive values of their min (-inf when fewer than k)."""
    if len(p) < k:
        return -math.inf
    if k == 1:
        return float(p.max())
    win = np.lib.stride_tricks.sliding_window_view(p, k)
    return float(win.min(axis=1).max())


def _logit(p: float) -> float:
    p = min(max(p, 1e-12), 1 - 1e-12)
    return math.log(p / (1 - p))


def choose_policy(success_p: Sequence[np.ndarray], failure_p: Sequence[np.ndarray],
                  failure_times: Sequence[np.ndarray], ks: Sequence[int] = K_CHOICES,
                  margin: float = MARGIN_LOGIT, tolerance: float | None = None
                  ) -> tuple[AlarmPolicy, list[dict]]:
    """The policy from (out-of-fold) training p sequences; also the table of candidates.

    ``tolerance``: share of training successes allowed to alarm (``floor(tolerance * n)``
    of them; default ``FA_TOLERANCE``, 0: none)."""
    tolerance = FA_TOLERANCE if tolerance is None else tolerance
    allowed = int(math.floor(tolerance * len(success_p) + 1e-9))
    rows = []
    for k in ks:
        stats = sorted((_run_stat(np.asarray(p), k) for p in success_p), reverse=True)
        top = stats[allowed] if len(stats) > allowed else 0.0
        top = max(top, 0.5)
        thr = min(THRESHOLD_CAP, max(0.5, 1 / (1 + math.exp(-(_logit(top) + margin)))))
        pol = AlarmPolicy(thr, k)
        delays = []
        for p, t in zip(failure_p, failure_times):
            j = pol.first_alarm(p)
            delays.append(t[j] - t[0] if j is not None else math.inf)
        alarmed = float(np.mean(np.isfinite(delays))) if delays else 0.0
        med = float(np.median(delays)) if delays else math.inf
        rows.append({"k": k, "threshold": thr, "alarmed": alarmed, "median_delay": med})
    best = min(rows, key=lambda r: (-round(r["alarmed"], 9), r["median_delay"], r["k"]))
    return AlarmPolicy(best["threshold"], best["k"]), rows


# ---------------------------------------------------------------------------- model

def _pipeline(seed: int) -> Pipeline:
    return Pipeline([("scale", StandardScaler()),
                     ("lr", LogisticRegression(C=C_REG, class_weight="balanced", max_iter=2000,
                                               random_state=seed))])


def _rows(tables: Sequence[PrefixTable], max_rows: int, seed: int
          ) -> tuple[np.ndarray, np.ndarray]:
    X, y = [], []
    for tb in tables:
        m, lab = tb.train_rows()
        if m.any():
            X.append(tb.X[m])
            y.append(lab[m])
    if not X:
        return np.empty((0, 0)), np.empty(0, int)
    X, y = np.concatenate(X), np.concatenate(y)
    if len(y) > max_rows:  # uniform, deterministic with the seed
        rng = np.random.default_rng(seed)
        keep = np.sort(rng.choice(len(y), max_rows, replace=False))
        X, y = X[keep], y[keep]
    return X, y


def _fit_scorer(tables: Sequence[PrefixTable], seed: int, max_rows: int) -> Pipeline:
    X, y = _rows(tables, max_rows, seed)
    if len(np.unique(y)) < 2:
        raise ValueError("anytime training needs success trials and failure trials with a "
                         "contact")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _pipeline(seed).fit(X, y)


class PrefixModel:
    """Scores a prefix: ``p_failure`` of the trial so far, plus its default alarm policy."""

    def __init__(self, seed: int = 0, max_rows: int = MAX_ROWS, profile: str = "online",
                 eval_period: float = EVAL_PERIOD) -> None:
        self.seed = seed
        self.max_rows = max_rows
        self.profile = profile
        self.eval_period = eval_period

    def fit(self, tables: Sequence[PrefixTable]) -> PrefixModel:
        """Train on the prefixes of ``tables`` (their trials only); choose the policy on
        out-of-fold p sequences of an inner split by trial."""
        tables = list(tables)
        y = np.array([tb.label for tb in tables])
        n_inner = min(INNER_FOLDS, int(np.bincount(y, minlength=2).min()))
        oof_d: list[np.ndarray | None] = [None] * len(tables)
        if n_inner >= 2:
            kf = StratifiedKFold(n_inner, shuffle=True, random_state=self.seed)
            for tr, te in kf.split(np.zeros(len(y)), y):
                inner = _fit_scorer([tables[i] for i in tr], self.seed, self.max_rows)
                for i in te:
                    oof_d[i] = inner.decision_function(tables[i].X)
        self.model_ = _fit_scorer(tables, self.seed, self.max_rows)
        for i, d in enumerate(oof_d):  # too few trials for inner CV: in-sample values
            if d is None:
                oof_d[i] = self.model_.decision_function(tables[i].X)
        rows = [tb.train_rows() for tb in tables]
        d_rows = np.concatenate([d[m] for d, (m, _) in zip(oof_d, rows)])
        y_rows = np.concatenate([lab[m] for m, lab in rows])
        self.platt_ = LogisticRegression(class_weight="balanced").fit(
            d_rows.reshape(-1, 1), y_rows)
        platt = Platt.from_sklearn(self.platt_)
        oof_p = [platt(d) for d in oof_d]
        self.policy_, self.policy_candidates_ = choose_policy(
            [p for p, tb in zip(oof_p, tables) if tb.label == 0],
            [p for p, tb in zip(oof_p, tables) if tb.label == 1],
            [tb.times for tb in tables if tb.label == 1])
        self.trained_on_ = {"trials": len(tables), "failures": int(y.sum()),
                            "rows": int(len(y_rows))}
        self.scorer_ = self.scorer()
        return self

    @property
    def policy(self) -> AlarmPolicy:
        return self.policy_

    def scorer(self) -> PrefixScorer:
        """The fitted model as plain arrays, scored with numpy (what a bundle ships)."""
        return PrefixScorer(LogisticScorer.from_sklearn(self.model_, self.platt_), self.policy_,
                            self.eval_period, self.profile)

    def summary(self) -> dict:
        """What a bundle's metadata says about this model (JSON types)."""
        return {"features": FEATURES_VERSION, "eval_period": self.eval_period,
                "profile": self.profile, "policy": self.policy.to_dict(),
                "trained_on": self.trained_on_, "warmup": WARMUP, "trailing": TRAILING}

    def p_failure_rows(self, X: np.ndarray) -> np.ndarray:
        """``p_failure`` of :func:`~rcbht_monitor.prefix.prefix_features` rows, as the shipped
        scorer computes it."""
        return self.scorer_.p_failure_rows(X)

    def p_failure(self, enc: Encoding) -> float:
        """``p_failure`` of a prefix encoding (an ``Encoder.snapshot()`` at a grid time)."""
        return self.scorer_.p_failure(enc)

    def p_table(self, table: PrefixTable) -> np.ndarray:
        return self.p_failure_rows(table.X)


# ------------------------------------------------------------------------ online helper

class AnytimeMonitor:
    """The online rule in one object: stream samples and states, get the grid evaluations.

    ``push_state(name, t)`` announces a state starting at ``t``; it enters the encoding
    with the first sample at or after ``t`` (stamped with that sample's time, as
    :meth:`Trial.reached_states`). ``push(t, wrench)`` returns the evaluations that became
    due, each ``{"t": grid time, "n": samples, "p_failure": p, "alarm": bool}``.
    """

    def __init__(self, model: PrefixModel, policy: AlarmPolicy | None = None,
                 config: TaxonomyConfig | None = None) -> None:
        self.model = model
        self.encoder = Encoder(config or load_config(model.profile))
        self.alarm = (policy or model.policy).start()
        self.period_ns = int(round(model.eval_period * 1e9))
        self.next_ns: int | None = None
        self.pending: list[tuple[str, float]] = []
        self.history: list[dict] = []

    def push_state(self, name: str, t: float) -> None:
        self.pending.append((name, float(t)))

    def _evaluate(self) -> dict:
        enc = self.encoder.snapshot()
        p = self.model.p_failure(enc)
        row = {"t": self.next_ns / 1e9, "n": enc.n_samples, "p_failure": p,
               "alarm": self.alarm.step(p)}
        self.history.append(row)
        self.next_ns += self.period_ns
        return row

    def push(self, t: float, wrench: Sequence[float]) -> list[dict]:
        t_ns = int(_ns(t))
        out = []
        if self.next_ns is None:
            self.next_ns = t_ns + self.period_ns
        while self.next_ns < t_ns and self.encoder.n:
            out.append(self._evaluate())
        while self.pending and self.pending[0][1] <= t:
            self.encoder.push_state(self.pending.pop(0)[0], t)
        self.encoder.push(t, wrench)
        if t_ns == self.next_ns:
            out.append(self._evaluate())
        return out


# -------------------------------------------------------------------------- protocol

def _finite(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def _q(v: Sequence[float], q: float) -> float | None:
    """Quantile with misses as +inf (None when it lands on a miss or there is no value)."""
    if not len(v):
        return None
    big = 1e300  # a miss, finite: inf would turn "lands exactly next to a miss" into nan
    x = float(np.quantile(np.minimum(np.asarray(v, float), big), q))
    return None if x >= big / 10 else x


def _trial_result(tb: PrefixTable, p: np.ndarray, policy: AlarmPolicy) -> dict:
    j = policy.first_alarm(p)
    t_alarm = float(tb.times[j]) if j is not None else None
    out = {"trial": tb.trial_id, "label": tb.label, "duration": tb.duration,
           "contact": None if tb.contact is None else tb.contact - tb.t0,
           "alarm": t_alarm is not None, "policy": policy.to_dict()}
    if t_alarm is not None:
        out["delay_start"] = t_alarm - tb.t0
        out["delay_contact"] = None if tb.contact is None else t_alarm - tb.contact
        out["fraction"] = (t_alarm - tb.t0) / tb.duration
    return out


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
    for key in ("delay_start", "delay_contact", "fraction"):
        pool = with_contact if key == "delay_contact" else fail
        allv = [r[key] if r["alarm"] else math.inf for r in pool]
        hit = [r[key] for r in pool if r["alarm"]]
        out[key] = {"median": _q(allv, 0.5), "p90": _q(allv, 0.9),
                    "median_alarmed": _q(hit, 0.5), "p90_alarmed": _q(hit, 0.9)}
    return out


def _curve(fold_items: list[tuple[PrefixTable, np.ndarray, AlarmPolicy]],
           thresholds: np.ndarray) -> list[dict]:
    out = []
    for thr in thresholds:
        res = [_trial_result(tb, p, AlarmPolicy(float(thr), pol.k)) for tb, p, pol in fold_items]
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
    """Repeated stratified k-fold CV of the prefix model + policy on one domain's tables."""
    tables = list(tables)
    y = np.array([tb.label for tb in tables])
    k = min(folds, int(np.bincount(y, minlength=2).min()))
    if k < 2:
        return {"skipped": f"needs 2 trials of each class, got {np.bincount(y, minlength=2)}"}
    thresholds = np.unique(np.concatenate([np.linspace(0.5, 0.95, 10),
                                           [0.97, 0.98, 0.99, 0.995, 0.999, 0.9999,
                                            0.99999, THRESHOLD_CAP]]))
    runs, curves, per_trial, policies, fit_s = [], [], [], [], []
    examples: dict[str, dict] = {}
    ex_idx = _pick_examples(tables)
    for r in progress(range(repeats), desc="repeats", unit="rep"):
        items: list[tuple[PrefixTable, np.ndarray, AlarmPolicy] | None] = [None] * len(tables)
        kf = StratifiedKFold(k, shuffle=True, random_state=seed + r)
        for tr, te in kf.split(np.zeros(len(y)), y):
            t_fit = time.perf_counter()
            model = PrefixModel(seed + r, max_rows).fit([tables[i] for i in tr])
            fit_s.append(time.perf_counter() - t_fit)
            policies.append({**model.policy.to_dict(), "candidates": model.policy_candidates_})
            for i in te:
                items[i] = (tables[i], model.p_table(tables[i]), model.policy)
        res = [_trial_result(*it) for it in items]
        runs.append(_summary(res))
        per_trial.append(res)
        curves.append(_curve(items, thresholds))
        if r == 0:
            for i in ex_idx:
                tb, p, pol = items[i]
                examples[tb.trial_id] = {
                    "label": tb.label, "t": (tb.times - tb.t0).round(4).tolist(),
                    "p": p.round(5).tolist(), "threshold": pol.threshold, "k": pol.k,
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
            ("delay_start", "median"), ("delay_start", "p90"), ("delay_contact", "median"),
            ("delay_contact", "p90"), ("fraction", "median"), ("fraction", "p90"),
            ("delay_start", "median_alarmed"), ("delay_contact", "median_alarmed"),
            ("fraction", "median_alarmed")]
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
            "missed_failures": missed, "false_alarm_trials": false_alarms,
            "fit_seconds_mean": float(np.mean(fit_s))}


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
    return {"oracle_alarmed_share": share(np.isfinite(frac)) if fail else None,
            "oracle_fraction_median": _q(frac, 0.5),
            "contact_after_half_share": share([(tb.contact - tb.t0) / tb.duration > 0.5
                                               for tb in touched]),
            "end_soon_after_contact_share": share([tb.t_end - tb.contact <= short
                                                   for tb in touched]),
            "end_soon_s": short}


def _domain(dataset: str) -> str:
    head = dataset.split("_", 1)[0].upper()
    return head if head in ("SIM", "REAL") else "ALL"


def anytime_protocol(encoded_or_trials: Sequence[Any], repeats: int = 3, seed: int = 0,
                     profile: str = "online", eval_period: float = EVAL_PERIOD,
                     cache_dir: str | Path | None = DEFAULT_CACHE, n_jobs: int = 2,
                     folds: int = 5, max_rows: int = MAX_ROWS, progress: bool = False) -> dict:
    """Repeated stratified CV of anytime detection on SIM and on REAL separately.

    ``encoded_or_trials``: :class:`Trial` or ``EncodedTrial`` objects (only ``.trial`` is
    used; the prefixes are re-encoded on the grid, cached in ``cache_dir``). Returns a
    JSON-able dict (see :func:`write_anytime_report`).
    """
    from tqdm import tqdm

    trials = [getattr(x, "trial", x) for x in encoded_or_trials]
    t_start = time.perf_counter()
    tables = prefix_tables(trials, profile, eval_period, cache_dir, n_jobs, progress)
    t_tables = time.perf_counter() - t_start
    domains: dict[str, list[PrefixTable]] = {}
    for tb in tables:
        domains.setdefault(_domain(tb.dataset), []).append(tb)

    def bar(it, **kw):
        return tqdm(it, disable=not progress, **kw)

    out: dict[str, Any] = {"protocol": "anytime", "profile": profile, "seed": seed,
                           "repeats": repeats, "eval_period": eval_period, "warmup": WARMUP,
                           "trailing_window": TRAILING, "contact_threshold_n": CONTACT_N,
                           "k_choices": list(K_CHOICES), "margin_logit": MARGIN_LOGIT,
                           "fa_tolerance": FA_TOLERANCE, "c_reg": C_REG,
                           "max_rows": max_rows, "domains": {}}
    for dom, items in sorted(domains.items()):
        t0 = time.perf_counter()
        out["domains"][dom] = domain_protocol(items, repeats, seed, folds, max_rows, bar)
        out["domains"][dom]["seconds"] = time.perf_counter() - t0
    out["timing"] = {"prefix_tables_s": t_tables, "total_s": time.perf_counter() - t_start}
    out["targets"] = targets(out)
    return out


def targets(metrics: dict) -> list[dict]:
    """The issue's targets, each with the measured value (mean over repeats) and met/not."""
    doms = metrics["domains"]
    rows = []

    def val(dom: str, key: str, stat: str = "mean"):
        d = doms.get(dom, {}).get("summary", {}).get(key)
        return None if d is None else d[stat]

    def add(name: str, dom: str, key: str, op: str, ref: float, stat: str = "max") -> None:
        v = val(dom, key, stat)
        ok = None if v is None else (v <= ref if op == "<=" else v >= ref)
        mean = val(dom, key, "mean")
        ok_mean = None if mean is None else (mean <= ref if op == "<=" else mean >= ref)
        rows.append({"target": name, "measured": v, "statistic": f"{stat} over repeats",
                     "met": ok, "mean": mean, "met_by_mean": ok_mean})

    add("SIM false-alarm rate = 0", "SIM", "false_alarm_rate", "<=", 0.0)
    add("REAL false-alarm rate <= 1/20", "REAL", "false_alarm_rate", "<=", 1 / 20)
    add("SIM failures alarmed before their end >= 95 %", "SIM", "alarmed_share", ">=", 0.95,
        "min")
    add("SIM median alarm within the first half of the trial", "SIM", "fraction/median", "<=",
        0.5)
    rows.append({"target": "SIM median delay after first contact (stated)",
                 "measured": val("SIM", "delay_contact/median"), "statistic": "mean over "
                 "repeats", "met": None})
    rows.append({"target": "REAL median delay after first contact (stated)",
                 "measured": val("REAL", "delay_contact/median"), "statistic": "mean over "
                 "repeats", "met": None})
    return rows


# ---------------------------------------------------------------------------- report

def _fmt(v, pct: bool = False, unit: str = "") -> str:
    if v is None:
        return "n/a"
    return f"{100 * v:.1f} %" if pct else f"{v:.2f}{unit}"


def _plot_curve(metrics: dict, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    doms = [(d, r) for d, r in metrics["domains"].items() if "curve" in r]
    fig = Figure(figsize=(5.2 * max(1, len(doms)), 4.2), dpi=110)
    FigureCanvasAgg(fig)
    for j, (dom, res) in enumerate(doms):
        ax = fig.add_subplot(1, len(doms), j + 1)
        for key, lab in (("median_delay_start", "from trial start"),
                         ("median_delay_contact", "from first contact")):
            pts = [(c[key], c["false_alarm_rate"], c["threshold"]) for c in res["curve"]
                   if c[key] is not None and c["false_alarm_rate"] is not None]
            if pts:
                x, fa, thr = zip(*pts)
                ax.plot(x, np.array(fa) * 100, "o-", ms=3, label=f"median delay {lab}")
                for xi, fi, ti in list(zip(x, fa, thr))[::3]:
                    ax.annotate(f"{ti:.6g}", (xi, fi * 100), fontsize=6, alpha=0.7)
        ax.set_xlabel("median alarm delay of failures [s] (misses count as never)")
        ax.set_ylabel("false-alarm rate on successes [%]")
        ax.set_title(f"{dom}: sweep of the threshold (per-fold models and k)", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


def _plot_examples(dom: str, res: dict, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ex = res["examples"]
    fig = Figure(figsize=(10, 1.9 * len(ex) + 0.6), dpi=110)
    FigureCanvasAgg(fig)
    for j, (tid, e) in enumerate(ex.items()):
        ax = fig.add_subplot(len(ex), 1, j + 1)
        ax.plot(e["t"], e["p"], lw=1.2, color="tab:red" if e["label"] else "tab:green")
        ax.axhline(e["threshold"], color="grey", ls="--", lw=0.8)
        for name, s in e["states"]:
            ax.axvline(s, color="tab:blue", lw=0.6, alpha=0.5)
            ax.text(s, 1.02, name[:3], fontsize=6, color="tab:blue", va="bottom")
        if e["contact"] is not None:
            ax.axvline(e["contact"], color="black", ls=":", lw=1)
        if e["alarm"] is not None:
            ax.axvline(e["alarm"], color="tab:red", lw=2)
        outcome = "failure" if e["label"] else "success"
        alarm = f"alarm at {e['alarm']:.2f} s" if e["alarm"] is not None else "no alarm"
        ax.set_title(f"{tid} ({outcome}): {alarm}; threshold {e['threshold']:.6g}, "
                     f"k={e['k']}", fontsize=8, loc="left")
        ax.set_ylim(-0.03, 1.12)
        ax.set_ylabel("p_failure", fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    ax.set_xlabel("time from trial start [s]  (dotted: first contact; thin blue: state "
                  "starts; thick red: alarm)", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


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
    _plot_curve(metrics, out / "anytime_curve.png")
    lines = ["# Anytime failure detection", "",
             f"Profile `{metrics['profile']}`, evaluation every {metrics['eval_period']} s of "
             f"message time (grid from the first sample), repeated stratified 5-fold CV by "
             f"trial, {metrics['repeats']} repeats, seed {metrics['seed']}, SIM and REAL "
             "separately. Every figure is the mean over repeats [min, max]; medians and p90 "
             "count a failure that never alarmed as 'never' (n/a when that is where the "
             "quantile lands). Delay from contact is over the failures that have a contact "
             f"(|F| {metrics['contact_threshold_n']} N off its start level); negative = the "
             "alarm came before contact.", "", "## Design", "",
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
             f"- Policy: k consecutive evaluations >= threshold; per k in "
             f"{metrics['k_choices']} the smallest threshold with at most "
             f"floor({metrics.get('fa_tolerance', 0):.3g} n) false alarms on the n training "
             f"successes (out-of-fold), + {metrics['margin_logit']} in logit; then the k with "
             "most training failures alarmed, then the earliest median alarm.",
             "", "## Targets", "",
             "| target | measured | met (worst repeat) | met (mean) |", "|---|---|---|---|"]
    yes = {True: "yes", False: "**no**", None: "(stated)"}
    for t in metrics["targets"]:
        mean = f"mean {_fmt(t['mean'])}, " if t.get("mean") is not None else ""
        lines.append(f"| {t['target']} | {mean}{t['statistic']} {_fmt(t['measured'])} | "
                     f"{yes[t['met']]} | {yes[t.get('met_by_mean')]} |")
    lines += ["", "## Per domain", ""]
    rows = (("false_alarm_rate", "false-alarm rate on successes", True, ""),
            ("alarmed_share", "failures alarmed before their end", True, ""),
            ("alarms_before_contact", "alarms before first contact (failures)", False, ""),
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
    lines += ["", "## Policies chosen on the training folds", ""]
    for d in doms:
        r = metrics["domains"][d]
        ks = sorted({p["k"] for p in r["policies"]})
        thr = [p["threshold"] for p in r["policies"]]
        chosen = [p["k"] for p in r["policies"]]
        lines.append(f"- {d}: k in {ks} (most often {max(ks, key=chosen.count)}), "
                     f"threshold {min(thr):.6g} - {max(thr):.6g} (median {np.median(thr):.6g}); "
                     f"model fit {r['fit_seconds_mean']:.1f} s per fold.")
        if r["false_alarm_trials"]:
            lines.append(f"  - successes with a false alarm in some repeat: "
                         f"{', '.join(r['false_alarm_trials'])}")
        lines.append(f"  - failures missed in some repeat: {len(r['missed_failures'])}")
    lines += ["", "## Figures", "", "- `anytime_curve.png`: false-alarm rate against median "
              "delay while sweeping the threshold (each fold keeps its own model and k).", ""]
    for d in doms:
        name = f"anytime_examples_{d}.png"
        _plot_examples(d, metrics["domains"][d], out / name)
        lines.append(f"- `{name}`: p_failure over time for 2 successes and 3 failures "
                     "(repeat 0), alarm marked.")
    timing = metrics.get("timing", {})
    lines += ["", f"Run time: prefix tables {timing.get('prefix_tables_s', 0):.0f} s (cached "
              f"after the first run), total {timing.get('total_s', 0):.0f} s."]
    path = out / "anytime.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def run_anytime(paths: Sequence[str | Path], out: str | Path, profile: str = "online",
                repeats: int = 3, seed: int = 0, progress: bool = False) -> dict:
    """Load the trials under ``paths``, run :func:`anytime_protocol`, write the report to
    ``out``; returns the metrics (what ``rcbht evaluate --protocol anytime`` calls)."""
    from .trials import iter_trials

    trials = list(iter_trials(list(paths), report=lambda w: None))
    if not trials:
        raise ValueError("no trials found under the given folders")
    metrics = anytime_protocol(trials, repeats=repeats, seed=seed, profile=profile,
                               progress=progress)
    write_anytime_report(metrics, out)
    return metrics
