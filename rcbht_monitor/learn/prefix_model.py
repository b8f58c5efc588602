"""The anytime prefix model: ``p_failure`` of the trial so far, trained on prefix tables.

**Labelling.** Every prefix of a success trial is a success. A prefix of a failure trial is a
failure from the trial's *first contact* on
(:func:`~rcbht_monitor.features.prefix.first_contact`); its prefixes before contact are left
out of training. Before contact the part is still in free motion and the force signal of a
failing trial is physically the same as that of a succeeding one: labelling those prefixes
"failure" would only teach the model recording differences between the datasets (start
transient, sensor offset) and make it alarm on successes that share them. A failure with no
contact at all contributes nothing. (The task's ``contact_force`` lies above the drift of the
approach before contact and well below the contact forces.)

**Model.** Standardised features, a class-balanced L2 logistic regression, and a Platt
sigmoid (class-balanced) fitted on out-of-fold decision values of an inner 3-fold split *by
trial* of the training trials, so ``p_failure`` is calibrated on prefixes of trials the
scoring model did not see. The policy's novelty gate
(:func:`~rcbht_monitor.learn.uncertainty.fit_prefix_novelty`) is fitted on the training
trials' prefix rows at or after their first contact, after the policy's thresholds; the
training trials' inner-CV alarms (:attr:`PrefixModel.oof_alarm_`) are gated with their
leave-one-trial-out novelty. The training rows are subsampled to at most ``max_rows``
(deterministic with the seed). The fitted model ships as a
:class:`~rcbht_monitor.learn.scoring.PrefixScorer`.

:class:`AnytimeMonitor` is the online rule in one object: the node evaluates at grid time
``g_j`` once a sample with ``t >= g_j`` arrives."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import StratifiedKFold
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler

from rcbht_monitor.features.prefix import (
    FEATURES_VERSION,
    TRAILING,
    WARMUP,
    ContactDetector,
    PrefixTable,
    current_state,
    prefix_features,
)
from rcbht_monitor.features.stream import EVAL_PERIOD, to_ns
from rcbht_monitor.learn.policy import ContactStatePolicy, choose_contact_policy, contact_seen
from rcbht_monitor.learn.scoring import LogisticScorer, Platt, PrefixScorer
from rcbht_monitor.learn.uncertainty import fit_prefix_novelty
from rcbht_monitor.taxonomy.config import TaxonomyConfig, load_config
from rcbht_monitor.taxonomy.encoder import Encoder, Encoding

MAX_ROWS = 20000
INNER_FOLDS = 3
C_REG = 0.01  # chosen among 0.001 / 0.01 / 0.1 on one CV repeat of the dev data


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
    """Scores a prefix: ``p_failure`` of the trial so far, plus its default alarm policy.

    Args:
        seed: the inner split's and the subsampling's seed.
        max_rows: training rows at the most (subsampled above).
        profile, eval_period: the taxonomy profile and the grid's period (s) the tables are
            made with, recorded in the scorer.
        novelty_gate: fit the policy's novelty gate.
    """

    def __init__(self, seed: int = 0, max_rows: int = MAX_ROWS, profile: str = "online",
                 eval_period: float = EVAL_PERIOD, novelty_gate: bool = True) -> None:
        self.seed = seed
        self.max_rows = max_rows
        self.profile = profile
        self.eval_period = eval_period
        self.novelty_gate = novelty_gate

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
        self.oof_p_ = oof_p  # the training trials' out-of-fold p (policy experiments)
        self.policy_, self.policy_candidates_ = choose_contact_policy(tables, oof_p)
        loo = self._fit_gate(tables) if self.novelty_gate else [None] * len(tables)
        # inner-CV alarms of the training trials (the decision policy counts them)
        self.oof_alarm_ = np.array([self.policy_.first_alarm(
            p, tb.state, contact_seen(tb.times, tb.contact), novelty=nov) is not None
            for tb, p, nov in zip(tables, oof_p, loo)], bool)
        self.trained_on_ = {"trials": len(tables), "failures": int(y.sum()),
                            "rows": int(len(y_rows))}
        self.scorer_ = self.scorer()
        return self

    def _fit_gate(self, tables: Sequence[PrefixTable]) -> list[np.ndarray]:
        """Attach the novelty gate to the chosen policy; per training trial the leave-one-
        trial-out novelty of each of its rows (NaN before contact, where it is not used)."""
        seen = [contact_seen(tb.times, tb.contact) for tb in tables]
        gate, loo = fit_prefix_novelty([tb.X[m] for tb, m in zip(tables, seen)])
        self.policy_ = replace(self.policy_, novelty_gate=gate)
        out = []
        for m, scores in zip(seen, loo):
            nov = np.full(len(m), np.nan)
            nov[m] = scores
            out.append(nov)
        return out

    @property
    def policy(self) -> ContactStatePolicy:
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
        """``p_failure`` of :func:`~rcbht_monitor.features.prefix.prefix_features` rows, as
        the shipped scorer computes it."""
        return self.scorer_.p_failure_rows(X)

    def p_failure(self, enc: Encoding) -> float:
        """``p_failure`` of a prefix encoding (an ``Encoder.snapshot()`` at a grid time)."""
        return self.scorer_.p_failure(enc)

    def p_table(self, table: PrefixTable) -> np.ndarray:
        return self.p_failure_rows(table.X)


class AnytimeMonitor:
    """The online rule in one object: stream samples and states, get the grid evaluations.

    ``push_state(name, t)`` announces a state starting at ``t``; it enters the encoding
    with the first sample at or after ``t`` (stamped with that sample's time, as
    :meth:`Trial.reached_states`). ``push(t, wrench)`` (samples at the task's period) returns
    the evaluations that became due, each ``{"t": grid time, "n": samples, "p_failure": p,
    "contact": first contact detected by then or None, "alarm": bool}``.
    """

    def __init__(self, model: PrefixModel, policy: ContactStatePolicy | None = None,
                 config: TaxonomyConfig | None = None) -> None:
        self.model = model
        self.config = config or load_config(model.profile)
        self.encoder = Encoder(self.config)
        self.contact = ContactDetector(self.config.task.contact_force,
                                       self.config.task.sample_period)
        self.alarm = (policy or model.policy).start()
        self.period_ns = int(round(model.eval_period * 1e9))
        self.next_ns: int | None = None
        self.evaluated_n = -1  # samples of the last evaluation
        self.pending: list[tuple[str, float]] = []
        self.history: list[dict] = []

    def push_state(self, name: str, t: float) -> None:
        self.pending.append((name, float(t)))

    def _evaluate(self) -> dict:
        enc = self.encoder.snapshot()
        x = prefix_features(enc)
        p = float(self.model.p_failure_rows(x)[0])
        state = self.config.states.index(current_state(enc)[0])
        c = self.contact.contact
        row = {"t": self.next_ns / 1e9, "n": enc.n_samples, "p_failure": p, "contact": c,
               "alarm": self.alarm.step(p, state, c is not None, x)}
        row["novelty"] = self.alarm.novelty
        self.history.append(row)
        self.next_ns += self.period_ns
        self.evaluated_n = enc.n_samples
        return row

    def push(self, t: float, wrench: Sequence[float]) -> list[dict]:
        t_ns = int(to_ns(t))
        out = []
        if self.next_ns is None:
            self.next_ns = t_ns + self.period_ns
        while self.next_ns < t_ns and self.encoder.n:
            if self.encoder.n != self.evaluated_n:
                out.append(self._evaluate())
            else:  # the prefix of the last evaluation: no grid time before this sample
                self.next_ns += -(-(t_ns - self.next_ns) // self.period_ns) * self.period_ns
        while self.pending and self.pending[0][1] <= t:
            self.encoder.push_state(self.pending.pop(0)[0], t)
        self.encoder.push(t, wrench)
        self.contact.push(t, wrench)
        if t_ns == self.next_ns:
            out.append(self._evaluate())
        return out
