"""The check of ``rcbht calibrate``: is the proposal better than the thresholds it replaces, on
the user's own labelled trials?

Every candidate threshold set (the task's own profile, the proposal and a few scalings of
it) encodes the same trials and is scored out of fold with the same stratified k-fold splits
by trial (:func:`~rcbht_monitor.evaluation.operator.run_splits`: the checkpoint classifiers,
with ``rcbht train``'s noise copies of each fold's training trials when ``augment`` is given,
and the three-outcome decision policy, as ``rcbht train`` fits them, on each fold's training
trials; without the hyper-parameter search and the anytime model, which cost the most). The
figures are the operator's, of the latched alarm of each held-out trial: false alarms on
successes, failures alarmed, the uncertain share of the checkpoint verdicts, and their
balanced accuracy. The classifiers are out of fold; the candidate thresholds are not: the
proposal is calibrated on every success given, a fold's held-out ones included (as the
thresholds a user then trains with), which favours it a little over the given thresholds.

One such CV moves by a trial or two with any change of the thresholds, even for a proposal
all but equal to the given ones, so two candidates are compared paired, on the same trials
(:func:`compare`): the one with fewer wrong trials (a false alarm or a missed failure) is
better only when an exact sign test on the trials where they differ says so (p <
:data:`ALPHA`); when their errors do not differ so, the one with fewer uncertain checkpoint
verdicts per trial, by the same test (the trial is the unit: a trial's verdicts are not
independent). The proposal is recommended unless another candidate is better than it
(:func:`best`).
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rcbht_monitor.evaluation.operator import (
    ALARMS,
    run_splits,
    stratified_splits,
    summarise_records,
)
from rcbht_monitor.features.checkpoints import EncodedTrial
from rcbht_monitor.io.trials import Trial
from rcbht_monitor.learn.augment import NoiseAugment
from rcbht_monitor.taxonomy.calibration import Calibration, calibrated_config, scaled
from rcbht_monitor.taxonomy.config import TaxonomyConfig

FOLDS = 3
ALPHA = 0.05  # the sign test's level (two-sided) for "better"
SCALINGS = (0.5, 2.0)  # the proposal times these, also checked
GIVEN, PROPOSAL = "given", "proposal"


class CheckError(ValueError):
    """Trials that cannot check a calibration (no failure, too few of a class)."""


@dataclass(frozen=True)
class Row:
    """One candidate's out-of-fold figures; ``errors`` (per trial, by trial id: a false
    alarm or a missed failure) and ``uncertain`` (per trial, the same order: its uncertain
    checkpoint verdicts) pair it with another candidate's on the same trials."""

    name: str
    successes: int
    false_alarms: int
    failures: int
    alarmed: int
    uncertain_share: float
    errors: tuple[bool, ...] = ()
    uncertain: tuple[int, ...] = ()

    @property
    def false_alarm_rate(self) -> float:
        return self.false_alarms / self.successes

    @property
    def alarmed_share(self) -> float:
        return self.alarmed / self.failures

    @property
    def balanced_accuracy(self) -> float:
        return (1.0 - self.false_alarm_rate + self.alarmed_share) / 2

    def key(self) -> tuple[float, float, float]:
        """Larger is better: balanced accuracy, then fewer false alarms, then fewer
        uncertain verdicts."""
        return (round(self.balanced_accuracy, 9), -self.false_alarm_rate,
                -round(self.uncertain_share, 9))


def labelled(trials: Sequence[Trial]) -> list[Trial]:
    """The trials with a known outcome, checked to hold both classes twice or more.

    Raises:
        CheckError: fewer than 2 successes or 2 failures (the message counts them).
    """
    out = [t for t in trials if t.outcome in ("success", "failure")]
    n = {k: sum(t.outcome == k for t in out) for k in ("success", "failure")}
    if min(n.values()) < 2:
        raise CheckError(
            f"cannot check the proposal: it needs labelled trials of both classes, 2 or more "
            f"each; the trials given have {n['success']} success(es) and {n['failure']} "
            "failure(s) (label failures with --labels LABELS.csv; --no-check skips the check)")
    return out


def scaled_name(factor: float) -> str:
    """The candidate name of the proposal scaled by ``factor`` (``proposal x2``)."""
    return f"{PROPOSAL} x{factor:g}"


def factor_of(name: str) -> float | None:
    """The proposal's factor in a candidate (1 for the proposal, None for ``given``).

    Raises:
        ValueError: not a candidate name (:func:`candidates`).
    """
    if name == GIVEN:
        return None
    if name == PROPOSAL:
        return 1.0
    head, _, factor = name.rpartition(" x")
    if head != PROPOSAL:
        raise ValueError(f"not a calibration candidate: {name!r}")
    return float(factor)


def candidates(cfg: TaxonomyConfig, cal: Calibration, folder: Path,
               scalings: Sequence[float] = SCALINGS) -> dict[str, TaxonomyConfig]:
    """The threshold sets checked: the task's profile, the proposal, its ``scalings``."""
    out = {GIVEN: cfg, PROPOSAL: calibrated_config(cfg.task, cal, folder)}
    for s in scalings:
        out[scaled_name(s)] = calibrated_config(cfg.task, scaled(cal, s), folder)
    return out


def score(trials: Sequence[Trial], cfg: TaxonomyConfig, name: str, folds: int,
          seed: int = 0, augment: NoiseAugment | None = None, n_jobs: int = 1) -> Row:
    """Out-of-fold figures of one configuration by stratified CV by trial (the same splits
    for any ``cfg``: they depend on the labels and ``seed`` only).

    Args:
        trials: the labelled trials.
        cfg: the taxonomy they are encoded with.
        name: the row's name.
        folds: the CV's folds.
        seed: the splits' and the training's seed.
        augment: the noisy copies each fold's classifiers also train on, of its training
            trials (None: none).
        n_jobs: processes encoding the trials.
    """
    from rcbht_monitor.learn.augment import augmented

    encoded = [EncodedTrial.of(t, cfg) for t in trials]
    y = np.array([t.outcome == "failure" for t in trials], int)
    copies = augmented(encoded, cfg, augment, n_jobs) if augment and augment.copies else None
    recs = run_splits(encoded, stratified_splits(y, folds, seed), None, cfg, seed,
                      search=False, copies=copies,
                      copy_weight=augment.weight if copies else None)
    s = summarise_records(recs)
    recs = sorted(recs, key=lambda r: r.trial)
    errors = tuple(bool(r.outcome()["alarm"]) != bool(r.label) for r in recs)
    uncertain = tuple(sum(d.uncertain for d in r.decisions if d.checkpoint not in ALARMS)
                      for r in recs)
    return Row(name, s["successes"], s["false_alarms"], s["failures"], s["alarmed"],
               float(s["uncertain_share"] or 0.0), errors, uncertain)


def check(trials: Sequence[Trial], cfg: TaxonomyConfig, cal: Calibration,
          folds: int = FOLDS, scalings: Sequence[float] = SCALINGS, seed: int = 0,
          progress: Callable[[str], None] = lambda name: None,
          augment: NoiseAugment | None = None, n_jobs: int = 1) -> list[Row]:
    """Every candidate's figures (:func:`candidates`, :func:`score`) on the labelled trials.

    Args:
        trials: the trials (those without an outcome are left out: :func:`labelled`).
        cfg: the task's taxonomy (the candidate ``given``).
        cal: the calibration whose proposal and its ``scalings`` are the other candidates.
        folds, seed, augment, n_jobs: as :func:`score`.
        scalings: the factors the proposal's thresholds are scaled by.
        progress: called with each candidate's name before it is scored.

    Raises:
        ValueError: fewer than 2 folds.
        CheckError: as :func:`labelled`.
    """
    if folds < 2:
        raise ValueError(f"the check needs 2 folds or more, got {folds}")
    used = labelled(trials)
    with tempfile.TemporaryDirectory() as tmp:
        sets = candidates(cfg, cal, Path(tmp), scalings)
        rows = []
        for name, c in sets.items():
            progress(name)
            rows.append(score(used, c, name, folds, seed, augment, n_jobs))
    return rows


def sign_test(a: Sequence[float], b: Sequence[float], alpha: float = ALPHA
              ) -> tuple[int, int, float]:
    """Exact two-sided sign test of two paired results on the items where they differ.

    Args:
        a, b: how bad each item is (True: bad), item by item.
        alpha: the significance level.

    Returns:
        ``(sign, differing, p)``: sign +1 when ``a`` is worse than ``b`` on significantly
        fewer items than the reverse (p < ``alpha``), -1 when on more, 0 when the test
        cannot tell; the count of items where they differ; the test's p.

    Raises:
        ValueError: ``a`` and ``b`` of different lengths (not paired).
    """
    from scipy.stats import binomtest

    if len(a) != len(b):
        raise ValueError(f"not paired: {len(a)} and {len(b)} items")
    only_a = sum(x > y for x, y in zip(a, b))
    only_b = sum(y > x for x, y in zip(a, b))
    n = only_a + only_b
    p = float(binomtest(only_a, n, 0.5).pvalue) if n else 1.0
    sign = 0 if p >= alpha else (1 if only_a < only_b else -1)
    return sign, n, p


def compare(a: Row, b: Row, alpha: float = ALPHA) -> tuple[int, str]:
    """Whether configuration ``a`` is better than ``b``: :func:`sign_test` on the wrong
    trials, then on the uncertain verdicts.

    Args:
        a, b: the two configurations' rows (the same trials, the same splits).
        alpha: as :func:`sign_test`.

    Returns:
        +1 when ``a`` is better, -1 when worse, 0 when the check cannot tell; and why.
    """
    sign, n, p = sign_test(a.errors, b.errors, alpha)
    if sign:
        return sign, f"{'fewer' if sign > 0 else 'more'} wrong trials ({n} differ, p = {p:.2g})"
    why = f"wrong on {n} different trial(s), p = {p:.2g}"
    usign, un, up = sign_test(a.uncertain, b.uncertain, alpha)
    if usign:
        return usign, (f"as many wrong trials ({why}), {'fewer' if usign > 0 else 'more'} "
                       f"uncertain verdicts ({un} trials differ, p = {up:.2g})")
    return 0, f"{why}; uncertain verdicts differ on {un} trial(s), p = {up:.2g}"


def best(rows: Sequence[Row], alpha: float = ALPHA) -> Row:
    """The proposal, unless candidates are better than it (:func:`compare`): then the best
    of those by :meth:`Row.key`."""
    prop = next(r for r in rows if r.name == PROPOSAL)
    better = [r for r in rows if r is not prop and compare(r, prop, alpha)[0] > 0]
    return max(better, key=Row.key) if better else prop


def table(rows: Sequence[Row], folds: int, given: str) -> list[str]:
    """The check's table and verdict, line by line.

    Args:
        rows: the candidates' rows (:func:`check`).
        folds: the CV's folds, as the table states them.
        given: what the given thresholds are, e.g. ``profile 'online' of hiro_snap.yaml``.
    """
    r0 = rows[0]
    lines = [f"check: {folds}-fold stratified CV by trial on {r0.successes} successes and "
             f"{r0.failures} failures (classifiers out of fold, the proposal calibrated on "
             "every success; the latched alarm of the checkpoint verdicts)",
             f"  {'thresholds':<16} {'false alarms':>14} {'failures alarmed':>17} "
             f"{'uncertain':>10} {'balanced acc':>13}"]
    for r in rows:
        lines.append(f"  {r.name:<16} {f'{r.false_alarms}/{r.successes}':>7} "
                     f"{100 * r.false_alarm_rate:5.1f}% {f'{r.alarmed}/{r.failures}':>10} "
                     f"{100 * r.alarmed_share:5.1f}% {100 * r.uncertain_share:9.1f}% "
                     f"{100 * r.balanced_accuracy:12.1f}%")
    lines.append(f"  ({GIVEN}: {given})")
    return lines + verdict(rows)


def verdict(rows: Sequence[Row], alpha: float = ALPHA) -> list[str]:
    """What the table says: whether the proposal is better than the given thresholds (and
    why), and the recommendation."""
    by = {r.name: r for r in rows}
    prop, given = by[PROPOSAL], by[GIVEN]
    sign, why = compare(prop, given, alpha)
    if sign > 0:
        out = [f"the proposal is better than the given thresholds: {why}"]
    elif sign < 0:
        out = [f"the proposal is NOT better than the given thresholds: it is worse, {why}"]
    else:
        out = ["the proposal is NOT better than the given thresholds: the check cannot tell "
               f"them apart ({why})"]
    top = best(rows, alpha)
    if top is prop:
        out.append(f"recommended: {PROPOSAL} (no candidate is better than it)")
    else:
        out.append(f"recommended: {top.name} (better than the proposal: "
                   f"{compare(top, prop, alpha)[1]})")
    return out
