"""Operator-level figures: what the latched failure alarm of a trial does, out of fold.

The monitor (:class:`~rcbht_monitor.online.monitor.MonitorCore`) latches a trial's failure
alarm at its first failure verdict (any checkpoint) or its anytime alarm. Here every trial
gets its decisions from models trained without it (:func:`fold_records`), the same latching
rule is applied (:func:`latch`), and the trial-level figures are summarised
(:func:`summarise_records`): the false-alarm rate on successes, the share of failures
alarmed, and when (fraction of the trial, delay after first contact).

A decision may carry a three-outcome ``outcome`` (``success`` / ``failure`` /
``uncertain``): only a confident failure (``verdict`` failure and ``outcome`` not
``uncertain``) raises the alarm; an ``uncertain`` decision is counted, never alarmed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from rcbht_monitor.evaluation.formatting import quantile, share
from rcbht_monitor.features.checkpoints import EncodedTrial
from rcbht_monitor.features.labels import domain_of, label_of
from rcbht_monitor.features.prefix import PrefixTable
from rcbht_monitor.learn.policy import checkpoint_alarms
from rcbht_monitor.taxonomy.config import TaxonomyConfig

ALARM = "alarm"  # the checkpoint name of an anytime alarm (as ``rcbht predict`` prints it)
# the alarm the ungated k-of-threshold policy (learn.policy.AlarmPolicy) would raise: kept
# beside the monitor's own, counted only when a summary asks for it
ALARM_UNGATED = "alarm:ungated"
# the monitor's contact-gated alarm without its novelty gate, kept and counted likewise
ALARM_NO_NOVELTY = "alarm:no-novelty-gate"
ALARMS = (ALARM, ALARM_UNGATED, ALARM_NO_NOVELTY)
UNCERTAIN = "uncertain"
FRACTIONS = (0.25, 0.5, 0.75, 1.0)  # "alarmed by this fraction of the trial"
CONTACT_DELAYS = (0.1, 0.2, 0.3, 0.5)  # s, "alarmed within this delay after contact"


@dataclass(frozen=True)
class Decision:
    """One decision the monitor gives a trial: a checkpoint verdict or the anytime alarm.

    ``t``: message time from the trial's first sample when the monitor gives it (a
    checkpoint's last sample; the alarm's grid time). ``outcome``: the three-outcome
    verdict when the model gives one (None: the verdict is confident). ``novelty``: the
    input's (a checkpoint's features; the alarm's prefix row), when known."""

    checkpoint: str
    t: float
    verdict: str
    p_failure: float
    outcome: str | None = None
    novelty: float | None = None

    @property
    def uncertain(self) -> bool:
        return self.outcome == UNCERTAIN or self.verdict == UNCERTAIN

    def alarms(self, threshold: float | None = None, alarm: str | None = ALARM) -> bool:
        """Whether this decision raises the latched alarm: a confident failure verdict or
        the anytime alarm of kind ``alarm``.

        Args:
            threshold: re-decide a checkpoint verdict as ``p_failure >= threshold`` (a
                trade-off sweep; an anytime alarm stays as it is); None: its verdict.
            alarm: the kind of anytime alarm that counts (:data:`ALARMS`); None: none.
        """
        if self.checkpoint in ALARMS:
            return self.checkpoint == alarm
        if self.uncertain:
            return False
        if threshold is not None:
            return self.p_failure >= threshold
        return checkpoint_alarms(self.outcome or self.verdict)

    @classmethod
    def from_verdict(cls, v: Mapping[str, Any], t: float) -> Decision:
        """From a ``rcbht predict`` record (``checkpoint``, ``verdict``, ``p_failure``,
        optional ``outcome``) given at message time ``t``."""
        return cls(v["checkpoint"], float(t), v["verdict"], float(v["p_failure"]),
                   v.get("outcome"))


def latch(decisions: Iterable[Decision], threshold: float | None = None,
          alarm: str | None = ALARM) -> Decision | None:
    """The decision that raises the trial's latched alarm.

    Args:
        decisions: the trial's decisions, in any order.
        threshold, alarm: as :meth:`Decision.alarms`.

    Returns:
        The earliest decision that alarms (at a tie the first given), or None: the trial
        never alarms.
    """
    first = None
    for d in decisions:
        if d.alarms(threshold, alarm) and (first is None or d.t < first.t):
            first = d
    return first


@dataclass
class TrialRecord:
    """One trial's out-of-fold decisions and facts (times in s from its first sample)."""

    trial: str
    domain: str
    label: int
    duration: float
    contact: float | None
    decisions: list[Decision]
    fold: int = -1

    def outcome(self, threshold: float | None = None, alarm: str | None = ALARM
                ) -> dict[str, Any]:
        """When and by what the latched alarm rose (``alarm_t`` None: never)."""
        first = latch(self.decisions, threshold, alarm)
        out: dict[str, Any] = {"alarm": first is not None, "alarm_t": None, "by": None,
                               "fraction": math.inf, "delay_contact": math.inf}
        if first is not None:
            out.update(alarm_t=first.t, by=first.checkpoint,
                       fraction=first.t / self.duration if self.duration > 0 else 1.0)
            if self.contact is not None:
                out["delay_contact"] = first.t - self.contact
        return out

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "decisions": [asdict(d) for d in self.decisions]}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TrialRecord:
        return cls(**{**d, "decisions": [Decision(**x) for x in d["decisions"]]})


def summarise_records(records: Sequence[TrialRecord], threshold: float | None = None,
                      alarm: str | None = ALARM) -> dict[str, Any]:
    """Trial-level figures of the latched alarm over ``records``.

    Args:
        records: the trials' records.
        threshold, alarm: as :meth:`Decision.alarms`.

    Returns:
        ``false_alarm_rate``: successes alarmed; ``alarmed_share``: failures alarmed by
        their end; ``by_fraction``/``by_contact_delay``: failures alarmed by that fraction of
        the trial / within that delay after first contact; medians count a miss as never;
        the uncertain shares count checkpoint decisions (every failure verdict is confident
        until the model gives an ``outcome``). A share without trials of its kind is None.
    """
    succ = [r for r in records if r.label == 0]
    fail = [r for r in records if r.label == 1]
    so = [r.outcome(threshold, alarm) for r in succ]
    fo = [r.outcome(threshold, alarm) for r in fail]
    touched = [o for r, o in zip(fail, fo) if r.contact is not None]
    cps = [d for r in records for d in r.decisions if d.checkpoint not in ALARMS]
    fail_cps = [d for r in fail for d in r.decisions if d.checkpoint not in ALARMS]
    out: dict[str, Any] = {
        "successes": len(succ), "failures": len(fail),
        "false_alarms": sum(o["alarm"] for o in so),
        "false_alarm_rate": share(sum(o["alarm"] for o in so), len(succ)),
        "false_alarms_by_anytime": sum(o["by"] in ALARMS for o in so),
        "alarmed": sum(o["alarm"] for o in fo),
        "alarmed_share": share(sum(o["alarm"] for o in fo), len(fail)),
        "alarmed_by_anytime_first": sum(o["by"] in ALARMS for o in fo),
        "by_fraction": {str(f): share(sum(o["fraction"] <= f for o in fo), len(fail))
                        for f in FRACTIONS},
        "fraction_median": quantile([o["fraction"] for o in fo], 0.5),
        "failures_with_contact": len(touched),
        "alarms_before_contact": sum(o["delay_contact"] < 0 for o in touched),
        "by_contact_delay": {str(s): share(sum(o["delay_contact"] <= s for o in touched),
                                            len(touched)) for s in CONTACT_DELAYS},
        "delay_contact_median": quantile([o["delay_contact"] for o in touched], 0.5),
        "uncertain_share": share(sum(d.uncertain for d in cps), len(cps)),
        "uncertain_share_failures": share(sum(d.uncertain for d in fail_cps), len(fail_cps)),
    }
    return out


# ------------------------------------------------------------------ out-of-fold decisions

def checkpoint_decisions(models: Mapping[str, Any], info: Mapping[str, Mapping[str, Any]],
                         e: EncodedTrial, decisions: Mapping[str, Any] | None = None
                         ) -> list[Decision]:
    """The verdict of every checkpoint a trial reaches, each at the time of the checkpoint's
    last sample.

    Args:
        models, info: the fitted classifiers and their metadata, as
            :func:`~rcbht_monitor.learn.training.train_checkpoints` returns them (a fallback
            checkpoint uses its fallback's classifier and layout).
        e: the trial.
        decisions: the decision scorers fitted on the same training trials
            (:func:`~rcbht_monitor.learn.training.fit_decision_policy`): each verdict then
            carries the monitor's three-outcome ``outcome``; None: verdicts only.
    """
    from rcbht_monitor.features.counts import FeatureSpec

    t0 = float(e.trial.t[0])
    out = []
    for name, cp in e.checkpoints.items():
        use = info[name].get("fallback") or name
        spec = FeatureSpec.from_dict(info[use]["spec"])
        x = spec.vector(cp.encoding)
        p = round(float(models[use].p_failure(x)), 6)  # as the monitor publishes and decides
        outcome, novelty = None, None
        if decisions:
            outcome, _, novelty = decisions[use].decide(p, np.asarray(x, float))
        out.append(Decision(name, float(e.trial.t[cp.n_samples - 1]) - t0,
                            "failure" if p >= 0.5 else "success", p, outcome, novelty))
    return out


def anytime_decisions(model: Any, ungated: Any, table: PrefixTable) -> list[Decision]:
    """The anytime alarms of a trial, none, one or more: the monitor's, the ungated
    policy's (:data:`ALARM_UNGATED`) and the one of the policy without its novelty gate
    (:data:`ALARM_NO_NOVELTY`). Each carries its prefix row's novelty (None without a gate).

    Args:
        model: the fitted prefix model (:class:`~rcbht_monitor.learn.prefix_model.
            PrefixModel`) with its contact- and novelty-gated policy.
        ungated: the ungated policy chosen on the same training trials.
        table: the trial's prefix table.
    """
    p = model.p_table(table)
    policy = model.policy
    gate = policy.novelty_gate
    out = []
    for kind, j in ((ALARM, policy.first_alarm_table(table, p)),
                    (ALARM_UNGATED, ungated.first_alarm(p)),
                    (ALARM_NO_NOVELTY, replace(policy, novelty_gate=None).first_alarm_table(
                        table, p))):
        if j is not None:
            novelty = gate.score(table.X[j]) if gate is not None else None
            out.append(Decision(kind, float(table.times[j] - table.t0), "failure", float(p[j]),
                                novelty=novelty))
    return out


def fold_records(train: Sequence[EncodedTrial], test: Sequence[EncodedTrial],
                 tables: Mapping[str, PrefixTable] | None, cfg: TaxonomyConfig,
                 seed: int = 0, search: bool = True, fold: int = -1,
                 copies: Copies | None = None, copy_weight: float | None = None
                 ) -> list[TrialRecord]:
    """Train on ``train`` only and give the decisions of every ``test`` trial.

    Args:
        train, test: the fold's training and test trials.
        tables: every trial's prefix table by trial id: the anytime model and its policy are
            trained too; None: checkpoint verdicts only.
        cfg: the taxonomy the trials were encoded with.
        seed: the training seed.
        search: pick the SVM hyper-parameters by inner CV (else linear, C=1).
        fold: the fold number each record carries.
        copies, copy_weight: noisy copies of ``train``'s trials and their weight, as
            :func:`~rcbht_monitor.learn.training.train_checkpoints` takes them.

    Returns:
        One record per ``test`` trial, in order.
    """
    from rcbht_monitor.evaluation.anytime import ungated_policy
    from rcbht_monitor.learn.prefix_model import PrefixModel
    from rcbht_monitor.learn.training import fit_decision_policy, train_checkpoints

    models, info = train_checkpoints(list(train), cfg, seed, search=search, copies=copies,
                                     copy_weight=copy_weight if copies else None)
    prefix = ungated = None
    if tables is not None:
        mine = [tables[e.trial.id] for e in train]
        prefix = PrefixModel(seed, profile=cfg.profile.name).fit(mine)
        ungated = ungated_policy(mine, prefix.oof_p_)
    # the decision thresholds as `rcbht train` fits them, on this fold's training trials
    fired = prefix.oof_alarm_ if prefix is not None else np.zeros(len(train), bool)
    decisions, _ = fit_decision_policy(list(train), models, info, fired)
    out = []
    for e in test:
        dec = checkpoint_decisions(models, info, e, decisions)
        table = tables[e.trial.id] if tables is not None else None
        if prefix is not None and table is not None:
            dec += anytime_decisions(prefix, ungated, table)
        contact = None if table is None or table.contact is None else \
            table.contact - table.t0
        out.append(TrialRecord(e.trial.id, domain_of(e.trial.dataset), label_of(e.trial),
                               float(e.trial.t_end - e.trial.t[0]), contact, dec, fold))
    return out


Splits = list[tuple[np.ndarray, np.ndarray]]
Copies = tuple[list[EncodedTrial], list[int]]  # encoded copies, the index each copies


def stratified_splits(labels: np.ndarray, folds: int, seed: int) -> Splits:
    """Stratified k-fold splits by trial (k capped by the smaller class)."""
    from sklearn.model_selection import StratifiedKFold

    k = min(folds, int(np.bincount(labels, minlength=2).min()))
    if k < 2:
        return []
    return list(StratifiedKFold(k, shuffle=True, random_state=seed).split(
        np.zeros(len(labels)), labels))


def run_splits(encoded: Sequence[EncodedTrial], splits: Splits,
               tables: Mapping[str, PrefixTable] | None, cfg: TaxonomyConfig, seed: int,
               search: bool = True, copies: Copies | None = None,
               copy_weight: float | None = None) -> list[TrialRecord]:
    """Every trial's out-of-fold record over ``splits`` (each trial in one test fold).

    Args:
        encoded: the trials the splits index.
        splits: ``(train, test)`` index arrays per fold (:func:`stratified_splits`).
        tables, cfg, seed, search, copy_weight: as :func:`fold_records`.
        copies: noisy copies of ``encoded``'s trials and the index of the trial each copies
            (:func:`~rcbht_monitor.learn.augment.augmented`): each fold also trains on the
            copies of its training trials.
    """
    out: list[TrialRecord] = []
    for f, (tr, te) in enumerate(splits):
        mine = None
        if copies:
            at = {int(i): k for k, i in enumerate(tr)}
            keep = [c for c, i in enumerate(copies[1]) if i in at]
            mine = ([copies[0][c] for c in keep], [at[copies[1][c]] for c in keep])
        out += fold_records([encoded[i] for i in tr], [encoded[i] for i in te], tables, cfg,
                            seed, search, f, mine, copy_weight)
    return out


# ------------------------------------------------------------------ aggregation

KEYS = ("false_alarm_rate", "alarmed_share", "fraction_median", "delay_contact_median",
        "alarms_before_contact", "uncertain_share")
WORSE_HIGH = {"false_alarm_rate", "fraction_median", "delay_contact_median",
              "alarms_before_contact", "uncertain_share"}
SWEEP = (0.5, 0.7, 0.9, 0.95, 0.99, 0.999)


def aggregate(runs: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Mean and worst repeat (highest false alarms, lowest share alarmed, ...) of the
    headline keys (a None repeat, e.g. a median that lands on a miss, counts as worst)."""
    out = {}
    for key in (*KEYS, "by_fraction/0.5", "by_fraction/1.0", "by_contact_delay/0.2"):
        vals = []
        for r in runs:
            v: Any = r
            for k in key.split("/"):
                v = v.get(k) if isinstance(v, Mapping) else None
            vals.append(v)
        ok = [float(v) for v in vals if v is not None]
        worst: float | None
        if len(ok) < len(vals) and key in WORSE_HIGH:
            worst = None  # a repeat where it is undefined (never): the worst
        elif ok:
            worst = max(ok) if key in WORSE_HIGH else min(ok)
        else:
            worst = None
        out[key] = {"mean": float(np.mean(ok)) if ok else None, "worst": worst,
                    "undefined": len(vals) - len(ok), "values": vals}
    return out


def sweep(records_by_repeat: Sequence[Sequence[TrialRecord]],
          thresholds: Sequence[float] = SWEEP) -> list[dict[str, Any]]:
    """The trade-off: the latched figures when a checkpoint verdict is a failure at
    ``p_failure >= threshold`` (the anytime alarm as chosen), mean and worst repeat."""
    out = []
    for thr in thresholds:
        runs = [summarise_records(recs, thr) for recs in records_by_repeat]
        agg = aggregate(runs)
        out.append({"threshold": thr, **{k: agg[k] for k in
                                         ("false_alarm_rate", "alarmed_share",
                                          "delay_contact_median")}})
    return out


def repeated(make_splits: Callable[[int], Splits], encoded: Sequence[EncodedTrial],
             tables: Mapping[str, PrefixTable] | None, cfg: TaxonomyConfig, repeats: int,
             seed: int = 0, search: bool = True,
             progress: Callable = lambda it, **kw: it, desc: str = "") -> dict[str, Any]:
    """Repeat :func:`run_splits` with new splits each time.

    Args:
        make_splits: the splits of a repeat, given its seed (``seed`` + the repeat).
        encoded, tables, cfg, search: as :func:`run_splits`.
        repeats: how many repeats.
        seed: the first repeat's seed.
        progress, desc: a progress bar over the repeats (``tqdm``-like) and its label.

    Returns:
        Per repeat the summary (``runs``), their aggregate (``summary``), the alarm
        variants', the checkpoint-threshold sweep and every record; ``{"skipped": ...}``
        when a repeat has no splits (fewer than 2 trials of a class).
    """
    per_repeat: list[list[TrialRecord]] = []
    for r in progress(range(repeats), desc=desc, unit="rep"):
        splits = make_splits(seed + r)
        if not splits:
            return {"skipped": "fewer than 2 trials of a class"}
        per_repeat.append(run_splits(encoded, splits, tables, cfg, seed + r, search))
    runs = [summarise_records(recs) for recs in per_repeat]
    variants = {name: aggregate([summarise_records(recs, alarm=kind) for recs in per_repeat])
                for name, kind in VARIANTS.items()}
    return {"repeats": repeats, "folds": len(make_splits(seed)), "runs": runs,
            "summary": aggregate(runs), "variants": variants, "sweep": sweep(per_repeat),
            "records": [[r.to_dict() for r in recs] for recs in per_repeat]}


# the latched alarm with another anytime alarm than the monitor's (same models, same folds)
VARIANTS = {"checkpoint verdicts only": None,
            "ungated anytime policy (shipped up to rcbht.model/3)": ALARM_UNGATED,
            "anytime policy without its novelty gate (rcbht.model/4)": ALARM_NO_NOVELTY}


def by_domain(encoded: Sequence[EncodedTrial]) -> dict[str, list[EncodedTrial]]:
    """The trials of each recording domain (SIM, REAL), in input order."""
    out: dict[str, list[EncodedTrial]] = {}
    for e in encoded:
        out.setdefault(domain_of(e.trial.dataset), []).append(e)
    return dict(sorted(out.items()))


def operator_cv(encoded: Sequence[EncodedTrial], tables: Mapping[str, PrefixTable] | None,
                cfg: TaxonomyConfig, repeats: int = 10, seed: int = 0, folds: int = 5,
                search: bool = True, progress: Callable = lambda it, **kw: it
                ) -> dict[str, Any]:
    """The latched alarm under repeated stratified k-fold CV by trial, per domain (one
    model set per fold: checkpoint classifiers, anytime model and policy) and, with more
    than one domain, for one model set over all of them (its figures per domain in
    ``parts``).

    Args:
        encoded, tables, cfg, search: as :func:`run_splits`.
        repeats, seed, progress: as :func:`repeated`.
        folds: k (capped by the smaller class).
    """
    out: dict[str, Any] = {"protocol": "stratified CV by trial", "domains": {}}
    groups = by_domain(encoded)
    if len(groups) > 1:  # one model set for every domain, as the shipped bundle
        groups["+".join(groups)] = list(encoded)
    for dom, items in groups.items():
        y = np.array([label_of(e.trial) for e in items])
        res = repeated(lambda s, y=y: stratified_splits(y, folds, s), items, tables, cfg,
                       repeats, seed, search, progress, f"operator {dom}")
        if "+" in dom and "records" in res:
            res["parts"] = _parts(res["records"])
        out["domains"][dom] = res
    return out


def _parts(records: Sequence[Sequence[Mapping[str, Any]]]) -> dict[str, dict[str, Any]]:
    """Per recording domain, the aggregate of a pooled run's records (and one repeat's
    summary, for the trial counts)."""
    out = {}
    for dom in sorted({r["domain"] for recs in records for r in recs}):
        runs = [summarise_records([TrialRecord.from_dict(r) for r in recs
                                   if r["domain"] == dom]) for recs in records]
        out[dom] = {"summary": aggregate(runs), "runs": runs[:1]}
    return out


def operator_thesis(encoded: Sequence[EncodedTrial], tables: Mapping[str, PrefixTable] | None,
                    cfg: TaxonomyConfig, seed: int = 0, search: bool = True) -> dict[str, Any]:
    """The latched alarm on the thesis protocol's fixed SIM test half, every model trained
    on the whole training half (one repeat).

    Args:
        encoded, tables, cfg, search: as :func:`run_splits`.
        seed: the split's and the training's seed.
    """
    from rcbht_monitor.evaluation.protocols import thesis_split

    sim = by_domain(encoded).get("SIM") or list(encoded)
    y = np.array([label_of(e.trial) for e in sim])
    train, test = thesis_split(y, seed)
    recs = run_splits(sim, [(train, test)], tables, cfg, seed, search)
    run = summarise_records(recs)
    return {"protocol": "thesis 50/50", "domains": {"SIM": {
        "repeats": 1, "folds": 1, "runs": [run], "summary": aggregate([run]),
        "records": [[r.to_dict() for r in recs]]}}}
