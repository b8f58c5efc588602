"""What ``rcbht calibrate`` measures of a task's success trials: the raw-segment slopes per
axis and each trial's peak first-contact deviation; the rule that turns them into thresholds
is :mod:`rcbht_monitor.taxonomy.calibration`."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rcbht_monitor.features.prefix import WARMUP, contact_deviation
from rcbht_monitor.io.trials import Trial, at_period
from rcbht_monitor.taxonomy.calibration import Calibration, CalibrationError, calibrate, pool
from rcbht_monitor.taxonomy.calibration import trial_slopes as _slopes
from rcbht_monitor.taxonomy.config import TaxonomyConfig


@dataclass
class TrialMeasures:
    """A trial's raw-segment slopes per axis and its peak contact deviation (N)."""

    trial_id: str
    dataset: str
    slopes: dict[str, np.ndarray]
    contact_peak: float


def measure(trial: Trial, cfg: TaxonomyConfig) -> TrialMeasures:
    """The measures of one trial, brought to the task's sample period first."""
    trial = at_period(trial, cfg.task.sample_period)
    dev = contact_deviation(trial)
    after = dev[trial.t >= float(trial.t[0]) + WARMUP]
    return TrialMeasures(trial.id, trial.dataset, _slopes(trial.t, trial.wrench, cfg),
                         float(after.max()) if len(after) else 0.0)


def success_trials(trials: Sequence[Trial], cfg: TaxonomyConfig) -> list[Trial]:
    """The success trials of ``trials``, checked to be of the task.

    Raises:
        CalibrationError: a trial with more state entries than the task has states (a trial
            of another task), or no success trial (the message counts the outcomes).
    """
    foreign = [t.id for t in trials if any(w.code == "extra-states" for w in t.warnings)]
    if foreign:
        raise CalibrationError(
            f"{len(foreign)} trial(s) have more state entries than task {cfg.task.name!r} has "
            f"states ({len(cfg.task.states)}: {', '.join(cfg.task.states)}), e.g. "
            f"{foreign[0]}: trials of another task? (give its task file with --task)")
    ok = [t for t in trials if t.outcome == "success"]
    if not ok:
        seen = Counter(t.outcome or "unknown" for t in trials)
        raise CalibrationError(
            "calibration needs success trials; the trials given are "
            + ", ".join(f"{n} {k}" for k, n in sorted(seen.items()))
            + " (label them with --labels LABELS.csv or --outcome success)")
    return ok


def propose(measures: Sequence[TrialMeasures], cfg: TaxonomyConfig,
            rule: str = "shares") -> Calibration:
    """The thresholds (and contact force) ``rule`` proposes from the measures of success
    trials. Raises as :func:`~rcbht_monitor.taxonomy.calibration.calibrate`."""
    return calibrate(pool([m.slopes for m in measures], cfg.axes), rule,
                     contact_peaks=[m.contact_peak for m in measures])


def describe(measures: Sequence[TrialMeasures]) -> str:
    """``"64 success trials (SIM_X: 30, REAL_Y: 34)"``: what a calibration came from."""
    per = Counter(m.dataset or "-" for m in measures)
    return (f"{len(measures)} success trial{'s' * (len(measures) != 1)} ("
            + ", ".join(f"{k}: {n}" for k, n in sorted(per.items())) + ")")
