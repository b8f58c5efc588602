"""Train a model bundle: one classifier per checkpoint, the failure-pattern model and the
anytime model, fitted with scikit-learn and exported as plain arrays
(:class:`~rcbht_monitor.learn.bundle.ModelBundle`)."""

from __future__ import annotations

import hashlib
import platform
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from rcbht_monitor import __version__
from rcbht_monitor.features.checkpoints import EncodedTrial
from rcbht_monitor.features.counts import FeatureSpec
from rcbht_monitor.features.labels import label_of
from rcbht_monitor.features.prefix import prefix_tables
from rcbht_monitor.features.stream import EVAL_PERIOD, grid_prefixes
from rcbht_monitor.learn.augment import NoiseAugment, augmented
from rcbht_monitor.learn.bundle import (
    FORMAT,
    SUCCESS_ONLY,
    ModelBundle,
    feature_names_sha,
    taxonomy_fingerprint,
)
from rcbht_monitor.learn.classifier import CheckpointClassifier
from rcbht_monitor.learn.pattern_model import FailurePatternModel
from rcbht_monitor.learn.prefix_model import PrefixModel
from rcbht_monitor.learn.scoring import SvmScorer
from rcbht_monitor.learn.success_only import (
    MIN_SUCCESSES,
    TARGET_SUCCESS_ONLY,
    SuccessOnlyDecision,
    count_columns,
    fit_success_only,
    trial_groups,
)
from rcbht_monitor.learn.uncertainty import (
    K_NEIGHBOURS,
    MARGIN_LOGIT,
    MIN_CONFIDENCE,
    NOVELTY_QUANTILE,
    TARGET_FALSE_ALARM,
    DecisionScorer,
    NoveltyScorer,
    TrainingView,
    fit_decisions,
)
from rcbht_monitor.learn.uncertainty import summary as decision_summary
from rcbht_monitor.taxonomy.config import TaxonomyConfig

MIN_PER_CLASS = 3
ALL_LAYERS = ("segments", "composites", "behaviors")
# chosen by the CV protocol on the HIRO task (docs/evaluation.md): the first state's own
# counts and signal ranges; every later checkpoint, one block of counts per state
FIRST_SPEC = FeatureSpec(ALL_LAYERS, "state", "count", extras=True)
LATER_SPEC = FeatureSpec(ALL_LAYERS, "per_state")


def default_specs(checkpoints: Iterable[str]) -> dict[str, FeatureSpec]:
    """The feature layout of each checkpoint of a task (its first state, then the rest)."""
    names = list(checkpoints)
    return {name: FIRST_SPEC if k == 0 else LATER_SPEC for k, name in enumerate(names)}


def library_versions() -> dict[str, str]:
    """The versions a bundle was trained with (recorded, not required to load it)."""
    import joblib
    import scipy
    import sklearn

    return {"python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "scikit-learn": sklearn.__version__,
            "joblib": joblib.__version__, "rcbht_monitor": __version__}


def _xy(encoded: list[EncodedTrial], checkpoint: str, spec: FeatureSpec,
        groups: list[int] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features, labels and group (``groups[i]``, default ``i``) of the trials reaching
    ``checkpoint``."""
    groups = list(range(len(encoded))) if groups is None else groups
    rows = [(spec.vector(e.checkpoints[checkpoint].encoding), label_of(e.trial), g)
            for e, g in zip(encoded, groups) if checkpoint in e.checkpoints]
    if not rows:
        return np.empty((0, 0)), np.empty(0, int), np.empty(0, int)
    return (np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
            np.array([r[2] for r in rows]))


def _fingerprint(encoded: list[EncodedTrial]) -> str:
    h = hashlib.sha256()
    for e in encoded:
        h.update(e.trial.id.encode())
        h.update(np.ascontiguousarray(e.trial.wrench).tobytes())
    return h.hexdigest()


def train_checkpoints(encoded: list[EncodedTrial], cfg: TaxonomyConfig, seed: int = 0,
                      specs: dict[str, FeatureSpec] | None = None, search: bool = True,
                      progress: Callable[[Iterable], Iterable] = lambda it: it,
                      copies: tuple[list[EncodedTrial], list[int]] | None = None,
                      copy_weight: float | None = None
                      ) -> tuple[dict[str, CheckpointClassifier], dict[str, dict[str, Any]]]:
    """One fitted classifier per checkpoint and each checkpoint's metadata.

    ``end`` is required; a checkpoint with fewer than ``MIN_PER_CLASS`` trials of a class
    falls back to the ``end`` classifier. Raises ``ValueError`` without both outcomes.
    ``copies``: extra training trials (noisy copies: :func:`~rcbht_monitor.learn.augment.
    augmented`) and the index in ``encoded`` of the trial each copies; they add rows, each in
    its trial's inner-CV group, and count in no ``trained_on`` figure; with ``copy_weight``
    the copies of a trial (reaching the checkpoint) weigh that much together, a trial 1.
    """
    specs = specs or default_specs(cfg.task.checkpoints)
    extra, of = copies or ([], [])
    models: dict[str, CheckpointClassifier] = {}
    info: dict[str, dict[str, Any]] = {}
    for name in progress(cfg.task.checkpoints):
        spec = specs[name]
        X, y, _ = _xy(encoded, name, spec)
        counts = {"success": int((y == 0).sum()), "failure": int((y == 1).sum())}
        entry = {"spec": spec.to_dict(), "trained_on": counts,
                 "feature_names_sha256": feature_names_sha(spec.names(cfg.axes, cfg.states)),
                 "fallback": None}
        if min(counts.values()) >= MIN_PER_CLASS or (name == "end" and min(counts.values())):
            groups = weight = None
            if extra:
                n = len(y)
                X, y, groups = _xy(list(encoded) + list(extra), name, spec,
                                   list(range(len(encoded))) + list(of))
                entry["augmented_rows"] = int(len(y) - n)
                if copy_weight is not None:  # a trial's copies weigh copy_weight together
                    size = np.bincount(groups, minlength=len(encoded)) - 1
                    weight = np.ones(len(y))
                    weight[n:] = copy_weight / np.maximum(size[groups[n:]], 1)
            clf = CheckpointClassifier(seed, search).fit(X, y, groups, weight)
            models[name] = clf
            entry["params"] = dict(clf.params_)
        elif name == "end":
            raise ValueError(f"training needs successes and failures; got {counts}")
        else:
            entry["fallback"] = "end"
        info[name] = entry
    for entry in info.values():  # a fallback uses the end checkpoint's spec
        if entry["fallback"]:
            entry["spec"] = info["end"]["spec"]
            entry["feature_names_sha256"] = info["end"]["feature_names_sha256"]
    return models, info


def train_bundle(encoded: list[EncodedTrial], cfg: TaxonomyConfig, seed: int = 0,
                 specs: dict[str, FeatureSpec] | None = None, search: bool = True,
                 failure_classes: bool = True, anytime: bool = True,
                 anytime_cache: str | Path | None = None,
                 progress: Callable[[Iterable], Iterable] = lambda it: it,
                 augment: NoiseAugment | None = None, n_jobs: int = 1,
                 target_false_alarm: float | None = None,
                 min_confidence: float = MIN_CONFIDENCE) -> ModelBundle:
    """Train every model of a bundle on ``encoded`` (see :func:`train_checkpoints`), and fit
    the decision thresholds for a trial-level false-alarm rate ``target_false_alarm``
    (None: ``TARGET_FALSE_ALARM``; confident failures at ``p_failure >= min_confidence`` at
    least) on their out-of-fold scores (:func:`fit_decision_policy`). Without a failure
    among ``encoded``: a success-only bundle (:func:`train_success_only`).

    ``augment``: the checkpoint classifiers also train on noisy copies of every trial
    (:mod:`~rcbht_monitor.learn.augment`, encoded over ``n_jobs`` processes); None or 0
    copies: on the trials only. The failure-pattern and anytime models never see copies.
    """
    check_outcomes(encoded)
    if not any(label_of(e.trial) for e in encoded):
        return train_success_only(encoded, cfg, specs, target_false_alarm)
    if target_false_alarm is None:
        target_false_alarm = TARGET_FALSE_ALARM
    copies = augmented(encoded, cfg, augment, n_jobs) if augment and augment.copies else None
    models, info = train_checkpoints(encoded, cfg, seed, specs, search, progress, copies,
                                     augment.weight if copies else None)
    failure_model = FailurePatternModel.train(encoded, seed) if failure_classes else None
    prefix_model = _train_anytime(encoded, cfg, seed, anytime_cache) if anytime else None
    scorers: dict[str, SvmScorer] = {k: m.scorer_ for k, m in models.items()}
    anytime_oof = prefix_model.oof_alarm_ if prefix_model else np.zeros(len(encoded), bool)
    decisions, decision_meta = fit_decision_policy(encoded, models, info, anytime_oof,
                                                   target_false_alarm, min_confidence)
    success_only = mix_success_only(encoded, cfg, models, info, decisions, decision_meta,
                                    anytime_oof, specs, target_false_alarm)
    for name in success_only:
        scorers.pop(name, None)
        decisions.pop(name, None)
    meta = _bundle_meta(encoded, cfg, info, decision_meta, seed,
                        failure_model.summary() if failure_model else None,
                        prefix_model.summary() if prefix_model else None,
                        augment.to_dict() if copies else None)
    return ModelBundle(meta, scorers, failure_model.scorer_ if failure_model else None,
                       prefix_model.scorer_ if prefix_model else None, _config=cfg,
                       decisions=decisions, success_only=success_only)


def _success_rows(encoded: list[EncodedTrial], cfg: TaxonomyConfig,
                  specs: dict[str, FeatureSpec], only: Iterable[str] | None = None
                  ) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], list[int]]:
    """Per checkpoint (of ``only``, default all), the raw rows of the successes reaching it
    and their indices among the successes; the successes' indices in ``encoded``."""
    succ = [i for i, e in enumerate(encoded) if label_of(e.trial) == 0]
    raw = {}
    for name in (only if only is not None else cfg.task.checkpoints):
        X, _, idx = _xy([encoded[i] for i in succ], name, specs[name])
        raw[name] = (X.reshape(len(idx), -1), idx)
    return raw, succ


def _count_columns(cfg: TaxonomyConfig, specs: dict[str, FeatureSpec]
                   ) -> dict[str, np.ndarray]:
    """Each checkpoint's count columns (what a success-only score roots)."""
    return {c: count_columns(spec, cfg.axes, cfg.states) for c, spec in specs.items()}


def _caught(outcomes: Iterable[str]) -> np.ndarray:
    return np.array([o == "failure" for o in outcomes], bool)


def mix_success_only(encoded: list[EncodedTrial], cfg: TaxonomyConfig,
                     models: dict[str, CheckpointClassifier], info: dict[str, dict[str, Any]],
                     decisions: dict[str, DecisionScorer], decision_meta: dict[str, Any],
                     anytime_oof: np.ndarray, specs: dict[str, FeatureSpec] | None,
                     target: float) -> dict[str, SuccessOnlyDecision]:
    """Every label counts: the checkpoints whose supervised classifier the labels do not
    support decide success-only instead (:mod:`~rcbht_monitor.learn.success_only`), and
    their decisions; ``info`` and ``decision_meta`` are updated to say so.

    A checkpoint that falls back to another's classifier, or whose own is trained on fewer
    than ``MIN_PER_CLASS`` failures (``end``, which never falls back), has no out-of-fold
    support: success-only. Else the training failures reaching it are decided
    both ways out of sample (the supervised classifier's inner-CV ``p_failure`` at its fitted
    thresholds; the success-only decision, whose reference holds successes only): it turns
    success-only when the failures caught by the success-only decision alone outnumber those
    caught by the supervised one alone by more than the square root of the failures reaching
    it (the noise of a count of them: a classifier that has its labels' support keeps its
    checkpoint unless the success-only decision clearly catches more). The success-only
    thresholds are then
    calibrated over the checkpoints that use them, for the same trial-level ``target``. A
    checkpoint fewer than ``MIN_SUCCESSES`` successes reach keeps its supervised decision."""
    specs = specs or default_specs(cfg.task.checkpoints)
    raw, succ = _success_rows(encoded, cfg, specs)
    able = [c for c in cfg.task.checkpoints if len(raw[c][1]) >= MIN_SUCCESSES]
    if not able:
        return {}
    groups = trial_groups([encoded[i].trial for i in succ])
    counts = _count_columns(cfg, specs)
    trial_wide, _ = fit_success_only({c: raw[c] for c in able}, groups, target, counts=counts)
    view, _ = training_view(encoded, models, info, anytime_oof)
    chosen, why = [], {}
    for name in able:
        if info[name]["fallback"] or min(info[name]["trained_on"].values()) < MIN_PER_CLASS:
            chosen.append(name)
            why[name] = f"falls back or fewer than {MIN_PER_CLASS} failures: no out-of-fold " \
                "support"
            continue
        fail = view.labels[view.rows[name]] == 1
        X, _, _ = _xy(encoded, name, specs[name])
        d = decisions[name].decision
        sup = _caught(d.decide(float(p), float(n))[0] for p, n in
                      zip(view.p[name][fail], view.novelty[name][fail]))
        one = _caught(trial_wide[name].decide(x)[1] for x in X[fail])
        b, c = int((one & ~sup).sum()), int((sup & ~one).sum())
        why[name] = (f"out of fold, failures caught: supervised {int(sup.sum())}, success-only "
                     f"{int(one.sum())} ({b} by success-only alone, {c} by supervised alone)")
        if b - c > np.sqrt(int(fail.sum())):  # beyond the count's noise: Poisson sd
            chosen.append(name)
    if not chosen:
        return {}
    raw, _ = _success_rows(encoded, cfg, specs, chosen)
    mixed, meta = fit_success_only(raw, groups, target, counts=counts)
    for name in chosen:
        spec = specs[name]
        info[name].update(spec=spec.to_dict(), fallback=None, decision=SUCCESS_ONLY,
                          feature_names_sha256=feature_names_sha(spec.names(cfg.axes,
                                                                            cfg.states)))
        decision_meta["thresholds"].pop(name, None)
    decision_meta["success_only"] = {**meta, "checkpoints": chosen, "why": why}
    return mixed


def _bundle_meta(encoded: list[EncodedTrial], cfg: TaxonomyConfig,
                 info: dict[str, dict[str, Any]], decision: dict[str, Any], seed: int,
                 failure_classes: dict[str, Any] | None = None,
                 anytime: dict[str, Any] | None = None,
                 augment: dict[str, Any] | None = None) -> dict[str, Any]:
    """A bundle's metadata: its task, taxonomy, checkpoints, models and training data."""
    return {
        "format": FORMAT,
        "task": cfg.task.identity(),
        "taxonomy_profile": cfg.profile.name,
        "taxonomy_sha256": taxonomy_fingerprint(cfg),
        "axes": list(cfg.axes),
        "checkpoints": info,
        "failure_classes": failure_classes,
        "anytime": anytime,
        "decision": decision,
        "libraries": library_versions(),
        "training": {"trials": len(encoded),
                     "datasets": dict(sorted(Counter(e.trial.dataset for e in encoded).items())),
                     "outcomes": dict(sorted(Counter(e.trial.outcome for e in encoded).items())),
                     "seed": seed, "data_sha256": _fingerprint(encoded),
                     "augment": augment},
    }


def check_outcomes(encoded: list[EncodedTrial]) -> None:
    """Raises ``ValueError`` saying what is needed when ``encoded`` can train no bundle: no
    success at all (only failures), or no failure and fewer than ``MIN_SUCCESSES``
    successes (too few for a success-only bundle)."""
    labels = [label_of(e.trial) for e in encoded]
    n_fail = sum(labels)
    n_succ = len(labels) - n_fail
    if not n_succ:
        raise ValueError(f"training needs successes: got {n_fail} failures and no success "
                         f"(label at least {MIN_SUCCESSES} successful trials for a "
                         "success-only bundle, or one success and one failure for a "
                         "supervised one)")
    if not n_fail and n_succ < MIN_SUCCESSES:
        raise ValueError(f"a success-only bundle (no failure labelled) needs at least "
                         f"{MIN_SUCCESSES} successes; got {n_succ} (record and label more "
                         "successful trials, or label a failure too)")


def train_success_only(encoded: list[EncodedTrial], cfg: TaxonomyConfig,
                       specs: dict[str, FeatureSpec] | None = None,
                       target: float | None = None) -> ModelBundle:
    """A success-only bundle (:mod:`~rcbht_monitor.learn.success_only`) from successes only:
    per checkpoint "unlike every success", calibrated out of sample for a trial-level
    false-alarm rate ``target`` (None: ``TARGET_SUCCESS_ONLY``); no anytime or failure-
    pattern model. Raises ``ValueError`` for a failure among ``encoded`` or too few
    successes (:func:`check_outcomes`)."""
    check_outcomes(encoded)
    if any(label_of(e.trial) for e in encoded):
        raise ValueError("success-only training takes successes only")
    target = TARGET_SUCCESS_ONLY if target is None else target
    specs = specs or default_specs(cfg.task.checkpoints)
    groups = trial_groups([e.trial for e in encoded])
    raw, _ = _success_rows(encoded, cfg, specs)
    info = {}
    for name in cfg.task.checkpoints:
        spec = specs[name]
        info[name] = {"spec": spec.to_dict(),
                      "trained_on": {"success": len(raw[name][1]), "failure": 0},
                      "feature_names_sha256": feature_names_sha(spec.names(cfg.axes,
                                                                           cfg.states)),
                      "fallback": None, "decision": SUCCESS_ONLY}
    decisions, meta = fit_success_only(raw, groups, target, counts=_count_columns(cfg, specs))
    return ModelBundle(_bundle_meta(encoded, cfg, info, meta, 0), {}, _config=cfg,
                       success_only=decisions)


def training_view(encoded: list[EncodedTrial], models: dict[str, CheckpointClassifier],
                  info: dict[str, dict[str, Any]], anytime_oof: np.ndarray
                  ) -> tuple[TrainingView, dict[str, np.ndarray]]:
    """The out-of-fold scores of the training trials (their inner-CV ``p_failure``, leave-
    one-out novelty, inner-CV anytime alarms) and each checkpoint's raw training rows."""
    labels = np.array([label_of(e.trial) for e in encoded], int)
    rows, p, nov, raw = {}, {}, {}, {}
    for name, clf in models.items():
        spec = FeatureSpec.from_dict(info[name]["spec"])
        X, _, idx = _xy(encoded, name, spec)
        rows[name], raw[name] = idx, X
        p[name] = np.round(clf.oof_p_[:len(idx)], 6)  # the rows of trials, not of copies
        nov[name] = np.round(NoveltyScorer.of(X, K_NEIGHBOURS).leave_one_out(), 6)
    view = TrainingView(labels, np.asarray(anytime_oof, bool), rows, p, nov)
    return view, raw


def fit_decision_policy(encoded: list[EncodedTrial], models: dict[str, CheckpointClassifier],
                        info: dict[str, dict[str, Any]], anytime_oof: np.ndarray,
                        target: float = TARGET_FALSE_ALARM,
                        min_confidence: float = MIN_CONFIDENCE
                        ) -> tuple[dict[str, DecisionScorer], dict[str, Any]]:
    """Each checkpoint classifier's decision scorer, fitted on the training trials' out-of-
    fold scores alone (:func:`~rcbht_monitor.learn.uncertainty.fit_decisions`), and what the
    bundle's metadata says about it (the thresholds and their out-of-fold figures)."""
    if not 0 <= target < 1:
        raise ValueError(f"the target false-alarm rate must be in [0, 1), got {target}")
    if not 0.5 <= min_confidence < 1:
        raise ValueError(f"the minimum confidence must be in [0.5, 1), got {min_confidence}")
    view, raw = training_view(encoded, models, info, anytime_oof)
    fitted = fit_decisions(view, target, floor=min_confidence)
    scorers = {c: DecisionScorer.build(raw[c], K_NEIGHBOURS, d)
               for c, d in fitted.items()}
    meta = {"target_false_alarm": target, "k": K_NEIGHBOURS,
            "novelty_quantile": NOVELTY_QUANTILE, "min_confidence": min_confidence,
            "margin_logit": MARGIN_LOGIT,
            "thresholds": {c: d.to_dict() for c, d in fitted.items()},
            "out_of_fold": decision_summary(view, fitted)}
    return scorers, meta


def _train_anytime(encoded: list[EncodedTrial], cfg: TaxonomyConfig, seed: int,
                   cache: str | Path | None) -> PrefixModel:
    """The anytime scorer on the prefixes of every training trial (policy by inner CV): the
    prefix tables their encoding pass made, else computed (and cached in ``cache``)."""
    tables = [e.prefixes for e in encoded]
    if any(tb is None or not np.array_equal(tb.times, grid_of(e)) for tb, e in
           zip(tables, encoded)):
        tables = prefix_tables([e.trial for e in encoded], cfg.profile.name, cache_dir=cache,
                               task=cfg.task)
    return PrefixModel(seed=seed, profile=cfg.profile.name).fit(tables)


def grid_of(e: EncodedTrial) -> np.ndarray:
    """The default anytime grid of a trial (what its prefix table must cover)."""
    return grid_prefixes(e.trial.t, EVAL_PERIOD)[0]
