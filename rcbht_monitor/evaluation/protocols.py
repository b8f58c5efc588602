"""Evaluation protocols: the thesis's learning curves (PT/RT) and repeated stratified CV,
with the majority, HLB-rule and raw-signal SVM baselines, and failure characterisation.

Every figure is a mean over repetitions with its standard deviation and worst repetition;
nothing is the best of many splits. Hyper-parameters come from inner CV on the training part.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from sklearn.metrics import confusion_matrix
from sklearn.model_selection import StratifiedKFold, train_test_split

from rcbht_monitor.features.checkpoints import EncodedTrial
from rcbht_monitor.features.counts import FeatureSpec
from rcbht_monitor.features.labels import domain_of, failure_class_of, label_of
from rcbht_monitor.features.pattern import N_FEATURES
from rcbht_monitor.learn.classifier import CheckpointClassifier
from rcbht_monitor.learn.pattern_model import FailurePatternModel
from rcbht_monitor.learn.training import default_specs

THESIS = {  # the thesis's own figures (ch. 4 and its raw results), for the report
    "early_accuracy": 0.9367, "early_balanced": 0.867, "early_success_recall": 0.745,
    "late_accuracy": 0.9971, "late_worst": 0.9896, "late_99_needs": 21,
    "pattern_rule_based": 0.88,
}
THESIS_LATE_SPEC = FeatureSpec(("behaviors",), "trial")  # LLB counts over the whole trial


@dataclass
class Task:
    """A binary task: features of one checkpoint for the trials that reach it."""

    name: str
    checkpoint: str
    X: np.ndarray
    y: np.ndarray
    ids: list[str]


def task(encoded: list[EncodedTrial], checkpoint: str, spec: FeatureSpec, name: str) -> Task:
    rows = [e for e in encoded if checkpoint in e.checkpoints]
    X = np.array([spec.vector(e.checkpoints[checkpoint].encoding) for e in rows])
    return Task(name, checkpoint, X, np.array([label_of(e.trial) for e in rows]),
                [e.trial.id for e in rows])


def raw_signal_task(encoded: list[EncodedTrial], checkpoint: str, n_points: int = 50) -> Task:
    """The raw-signal baseline task (Rodriguez et al. 2010 style): each axis of the
    checkpoint's state window (``approach``) or of the whole trial (``end``) resampled,
    concatenated.

    Args:
        encoded: the trials.
        checkpoint: ``approach`` or ``end``.
        n_points: the samples each axis is resampled to.
    """
    X, y, ids = [], [], []
    for e in encoded:
        if checkpoint not in e.checkpoints:
            continue
        cp, tr = e.checkpoints[checkpoint], e.trial
        lo = cp.start if checkpoint != "end" else tr.t[0]
        mask = (tr.t >= lo) & (tr.t <= cp.end)
        t, w = tr.t[mask], tr.wrench[mask]
        grid = np.linspace(t[0], t[-1], n_points)
        X.append(np.concatenate([np.interp(grid, t, w[:, a]) for a in range(w.shape[1])]))
        y.append(label_of(tr))
        ids.append(tr.id)
    return Task(f"raw-signal SVM ({checkpoint})", checkpoint, np.array(X), np.array(y), ids)


def hlb_predictions(encoded: list[EncodedTrial], checkpoint: str) -> tuple[np.ndarray, np.ndarray]:
    """The original's rule layer: failure unless every HLB entry up to the checkpoint passed."""
    pred, y = [], []
    for e in encoded:
        if checkpoint not in e.checkpoints:
            continue
        hlb = e.checkpoints[checkpoint].encoding.hlb
        pred.append(int(not all(hlb)))
        y.append(label_of(e.trial))
    return np.array(pred), np.array(y)


def metrics(y: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    """Accuracy, balanced accuracy and per-class recall (1 = failure)."""
    rec = {}
    for cls, name in ((0, "success_recall"), (1, "failure_recall")):
        m = y == cls
        rec[name] = float((pred[m] == cls).mean()) if m.any() else float("nan")
    bal = np.nanmean([rec["success_recall"], rec["failure_recall"]])
    return {"accuracy": float((pred == y).mean()), "balanced_accuracy": float(bal), **rec}


def summarise(runs: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    """Mean, sd and worst (minimum) of every metric over repetitions."""
    out = {}
    for key in runs[0]:
        v = np.array([r[key] for r in runs], float)
        out[key] = {"mean": float(np.nanmean(v)), "sd": float(np.nanstd(v)),
                    "worst": float(np.nanmin(v)), "n": len(v)}
    return out


Factory = Callable[[int], object]


def svm_factory(search: bool = True) -> Factory:
    return lambda seed: CheckpointClassifier(seed=seed, search=search)


def repeated_cv(t: Task, make: Factory, repeats: int = 10, folds: int = 5,
                seed: int = 0) -> list[dict[str, float]]:
    """Repeated stratified k-fold CV; one metrics dict per repetition (pooled over folds)."""
    runs = []
    k = min(folds, int(np.bincount(t.y).min()))
    for r in range(repeats):
        pred = np.empty_like(t.y)
        for tr, te in StratifiedKFold(k, shuffle=True, random_state=seed + r).split(t.X, t.y):
            pred[te] = make(seed + r).fit(t.X[tr], t.y[tr]).predict(t.X[te])
        runs.append(metrics(t.y, pred))
    return runs


def majority_cv(t: Task, repeats: int = 10, folds: int = 5, seed: int = 0) -> list[dict]:
    """Always the majority class of the training folds."""
    runs = []
    k = min(folds, int(np.bincount(t.y).min()))
    for r in range(repeats):
        pred = np.empty_like(t.y)
        for tr, te in StratifiedKFold(k, shuffle=True, random_state=seed + r).split(t.X, t.y):
            pred[te] = int(t.y[tr].mean() >= 0.5)
        runs.append(metrics(t.y, pred))
    return runs


def thesis_split(y: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The fixed stratified 50/50 split (train half, test half) of the thesis protocol."""
    idx = np.arange(len(y))
    return train_test_split(idx, test_size=0.5, stratify=y, random_state=seed)


def _ratio_order(y: np.ndarray, idx: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A random order of ``idx`` interleaving 1 success per 4 failures while both last."""
    succ = rng.permutation(idx[y[idx] == 0])
    fail = rng.permutation(idx[y[idx] == 1])
    out, s, f = [], 0, 0
    while s < len(succ) or f < len(fail):
        if s < len(succ):
            out.append(succ[s])
            s += 1
        out.extend(fail[f:f + 4])
        f += 4
    return np.array(out)


def learning_sizes(y_train: np.ndarray, step: int = 5) -> list[int]:
    """5, 10, ... while the 1:4 ratio holds, then the whole training half."""
    n_s = int((y_train == 0).sum())
    cap = min(len(y_train), 5 * n_s)
    sizes = list(range(step, cap + 1, step))
    if not sizes or sizes[-1] != len(y_train):  # fewer than ``step`` trials: the whole half
        sizes.append(len(y_train))
    return sizes


def thesis_curves(t: Task, search: bool = True, repetitions: int = 100, seed: int = 0,
                  progress: Callable = lambda it, **kw: it) -> dict:
    """Accuracy on the fixed test half for growing training sets.

    PT (preset training): per repetition one random 1:4 order of the training half, and the
    training sets are its growing prefixes (nested). RT (random training): at every size an
    independent random draw with the same 1:4 ratio.

    Args:
        t: the task's features and labels.
        search: choose the SVM hyper-parameters once by inner CV on the training half
            (never on the test half), used at every size; else linear, C=1.
        repetitions: PT orders and RT draws.
        seed: the split's and the draws' seed.
        progress: wraps the repetitions for a progress bar (``tqdm``-like).
    """
    tr_idx, te_idx = thesis_split(t.y, seed)
    params = CheckpointClassifier(seed, search).fit(t.X[tr_idx], t.y[tr_idx]).params_

    def make(s: int) -> CheckpointClassifier:
        return CheckpointClassifier(s, params=params)

    sizes = learning_sizes(t.y[tr_idx])
    curves = {m: np.full((repetitions, len(sizes)), np.nan) for m in ("PT", "RT")}
    detail: dict[str, list] = {"PT": [], "RT": []}
    for r in progress(range(repetitions), desc=t.name, unit="rep"):
        rng = np.random.default_rng(seed * 1000 + r)
        order = _ratio_order(t.y, tr_idx, rng)
        for j, n in enumerate(sizes):
            for method in ("PT", "RT"):
                pick = order[:n] if method == "PT" else _ratio_order(t.y, tr_idx, rng)[:n]
                if len(np.unique(t.y[pick])) < 2:
                    continue
                clf = make(seed + r).fit(t.X[pick], t.y[pick])
                m = metrics(t.y[te_idx], clf.predict(t.X[te_idx]))
                curves[method][r, j] = m["accuracy"]
                if n == sizes[-1]:
                    detail[method].append(m)
    return {"sizes": sizes, "train": len(tr_idx), "test": len(te_idx), "params": params,
            "test_successes": int((t.y[te_idx] == 0).sum()),
            "curves": {m: c.tolist() for m, c in curves.items()},
            "full_half": {m: summarise(d) for m, d in detail.items() if d}}


def pattern_cv(encoded: list[EncodedTrial], repeats: int = 5, folds: int = 5,
               seed: int = 0) -> dict:
    """Repeated k-fold CV of the failure-pattern model on the failures of a known class."""
    rows = [(e, failure_class_of(e.trial)) for e in encoded]
    rows = [(e, c) for e, c in rows if c is not None]
    if len({c for _, c in rows}) < 2:
        return {}
    y = np.array([c for _, c in rows])
    classes = sorted(set(y))
    accs, conf = [], np.zeros((len(classes), len(classes)), int)
    for r in range(repeats):
        pred = np.empty(len(y), dtype=object)
        kf = StratifiedKFold(folds, shuffle=True, random_state=seed + r)
        strata = np.where(np.isin(y, [c for c in classes if (y == c).sum() >= folds]), y, "rare")
        for tr, te in kf.split(y, strata):
            model = FailurePatternModel.train([rows[i][0] for i in tr], seed + r)
            pred[te] = [model.predict_features(rows[i][0].pattern) for i in te]
        accs.append(float((pred == y).mean()))
        conf += confusion_matrix(y, pred.astype(str), labels=classes)
    per_class = {c: float(conf[i, i] / conf[i].sum()) for i, c in enumerate(classes)}
    return {"accuracy": {"mean": float(np.mean(accs)), "sd": float(np.std(accs)),
                         "worst": float(np.min(accs)), "n": repeats},
            "classes": classes, "counts": {c: int((y == c).sum()) for c in classes},
            "per_class_accuracy": per_class, "confusion": conf.tolist(),
            "n_features": N_FEATURES}


def cv_protocol(encoded: list[EncodedTrial], repeats: int = 10, seed: int = 0,
                search: bool = True, progress: Callable = lambda it, **kw: it) -> dict:
    """Repeated stratified 5-fold CV per domain, SIM→REAL transfer, and the baselines.

    Args:
        encoded: the trials.
        repeats: the CV's repeats.
        seed: the splits' and the classifiers' seed.
        search: the SVM hyper-parameters by inner CV (else linear, C=1).
        progress: a progress bar (``tqdm``-like), advanced by each domain done.
    """
    make = svm_factory(search)
    domains: dict[str, list[EncodedTrial]] = {}
    for e in encoded:
        domains.setdefault(domain_of(e.trial.dataset), []).append(e)
    if len(domains) > 1:
        domains["+".join(sorted(domains))] = list(encoded)  # what one pooled bundle sees
    results: dict[str, dict] = {}
    specs = _specs(encoded)
    first = next(iter(specs))
    for dom, items in sorted(domains.items()):
        dom_res: dict[str, dict] = {}
        for cp, spec in specs.items():
            t = task(items, cp, spec, f"{dom} {cp}")
            if len(t.y) == 0 or np.bincount(t.y, minlength=2).min() < 2:
                continue
            rows = {"rcbht svm": summarise(repeated_cv(t, make, repeats, seed=seed)),
                    "majority": summarise(majority_cv(t, repeats, seed=seed))}
            hp, hy = hlb_predictions(items, cp)
            rows["hlb rule"] = summarise([metrics(hy, hp)])
            if cp in (first, "end"):
                raw = raw_signal_task(items, cp)
                rows["raw-signal svm"] = summarise(repeated_cv(raw, make, repeats, seed=seed))
            if cp == "end":
                th = task(items, cp, THESIS_LATE_SPEC, f"{dom} end thesis")
                rows["thesis late features (LLB counts)"] = summarise(
                    repeated_cv(th, make, repeats, seed=seed))
            dom_res[cp] = {"n": len(t.y), "failures": int(t.y.sum()), "rows": rows}
        results[dom] = dom_res
        list(progress([dom], desc="cv", unit="domain"))
    if "SIM" in domains and "REAL" in domains:
        results["SIM->REAL"] = _transfer(domains["SIM"], domains["REAL"], make, seed)
    pat = pattern_cv(encoded, seed=seed)
    return {"protocol": "cv", "repeats": repeats, "domains": results, "failure_pattern": pat}


def _specs(encoded: list[EncodedTrial]) -> dict:
    """The default feature layout of each checkpoint of the trials' task."""
    return default_specs((*encoded[0].checkpoints["end"].encoding.task_states, "end"))


def _transfer(train: list[EncodedTrial], test: list[EncodedTrial], make: Factory,
              seed: int) -> dict:
    out = {}
    specs = _specs(train)
    for cp in (next(iter(specs)), "end"):
        a = task(train, cp, specs[cp], "SIM")
        b = task(test, cp, specs[cp], "REAL")
        clf = make(seed).fit(a.X, a.y)
        out[cp] = {"n": len(b.y), "failures": int(b.y.sum()),
                   "rows": {"rcbht svm": summarise([metrics(b.y, clf.predict(b.X))])}}
    return out


def thesis_protocol(encoded: list[EncodedTrial], repetitions: int = 100, seed: int = 0,
                    search: bool = True, progress: Callable = lambda it, **kw: it) -> dict:
    """The thesis protocol on the SIM trials: early (Approach, primitive labels) and late
    (whole trial: our per-state layers, and the thesis's LLB counts).

    Args:
        encoded: the trials (the SIM ones are used).
        repetitions, seed, search, progress: as :func:`thesis_curves`.
    """
    sim = [e for e in encoded if domain_of(e.trial.dataset) == "SIM"] or encoded
    specs = _specs(sim)
    first = next(iter(specs))
    tasks = [task(sim, first, specs[first], f"early ({first.capitalize()}, all layers)"),
             task(sim, "end", specs["end"], "late (whole trial, per-state layers)"),
             task(sim, "end", THESIS_LATE_SPEC, "late (whole trial, LLB counts: thesis)")]
    out = {}
    for t in tasks:
        res = thesis_curves(t, search, repetitions, seed, progress)
        tr_idx, te_idx = thesis_split(t.y, seed)
        res["majority_test_accuracy"] = float((t.y[te_idx] == 1).mean())
        out[t.name] = res
    return {"protocol": "thesis", "repetitions": repetitions, "tasks": out}
