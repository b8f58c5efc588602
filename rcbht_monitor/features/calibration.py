"""What ``rcbht calibrate`` measures of a task's success trials -- the raw-segment slopes per
axis and each trial's peak first-contact deviation -- and the fixed point of thresholds and
segmentation cut-offs (:func:`calibrate_trials`); the rule that turns slopes into thresholds
is :mod:`rcbht_monitor.taxonomy.calibration`."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from rcbht_monitor.features.prefix import WARMUP, contact_deviation
from rcbht_monitor.io.trials import Trial, at_period
from rcbht_monitor.taxonomy.calibration import (
    DEFAULT_RULE,
    Calibration,
    CalibrationError,
    calibrate,
    cutoffs,
    exceedance,
    pool,
    scaled,
)
from rcbht_monitor.taxonomy.calibration import trial_segments as _segments
from rcbht_monitor.taxonomy.config import TaxonomyConfig

TOLERANCE = 0.01  # fixed point: each axis's threshold factor consistent within 1 %
MAX_ITERATIONS = 8


@dataclass
class TrialMeasures:
    """A trial's raw-segment slopes and durations (s) per axis and its peak contact
    deviation (N)."""

    trial_id: str
    dataset: str
    slopes: dict[str, np.ndarray]
    contact_peak: float
    durations: dict[str, np.ndarray]


def measure(trial: Trial, cfg: TaxonomyConfig) -> TrialMeasures:
    """The measures of one trial, brought to the task's sample period first."""
    trial = at_period(trial, cfg.task.sample_period)
    dev = contact_deviation(trial)
    after = dev[trial.t >= float(trial.t[0]) + WARMUP]
    segs = _segments(trial.t, trial.wrench, cfg)
    return TrialMeasures(trial.id, trial.dataset, {ax: g for ax, (g, _) in segs.items()},
                         float(after.max()) if len(after) else 0.0,
                         {ax: d for ax, (_, d) in segs.items()})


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


def pooled(measures: Sequence[TrialMeasures], axes: Sequence[str]
           ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The slopes and the durations of every trial's raw segments, pooled per axis."""
    return (pool([m.slopes for m in measures], axes),
            pool([m.durations for m in measures], axes))


def propose(measures: Sequence[TrialMeasures], cfg: TaxonomyConfig,
            rule: str = DEFAULT_RULE) -> Calibration:
    """The thresholds (and contact force) a rule proposes, each label class at its HIRO
    share of the segments' time (not of their count: sensor noise splits a quiet stretch
    into many short segments of small slopes, which would pull every count quantile down;
    the time they cover stays the same).

    Args:
        measures: the measures of the success trials.
        cfg: the taxonomy whose axes are calibrated.
        rule: the thresholds' rule (:data:`~rcbht_monitor.taxonomy.calibration.RULES`).

    Raises:
        ValueError, CalibrationError: as :func:`~rcbht_monitor.taxonomy.calibration.calibrate`.
    """
    slopes, durations = pooled(measures, cfg.axes)
    return calibrate(slopes, rule, contact_peaks=[m.contact_peak for m in measures],
                     durations=durations)


def rescaled(cal: Calibration, measures: Sequence[TrialMeasures], factor: float,
             axes: Sequence[str]) -> Calibration:
    """``cal`` times ``factor`` (:func:`~rcbht_monitor.taxonomy.calibration.scaled`), its
    shares measured again on the same segments.

    Args:
        cal: the calibration.
        measures: the segments' measures it was made from (:func:`calibrate_trials`).
        factor: the thresholds' factor.
        axes: the axes measured.
    """
    out = scaled(cal, factor)
    slopes, dur = pooled(measures, axes)
    return replace(out, shares={ax: tuple(float(v) for v in exceedance(
        slopes[ax], out.thresholds[ax], dur[ax])) for ax in axes})


def describe(measures: Sequence[TrialMeasures]) -> str:
    """``"64 success trials (SIM_X: 30, REAL_Y: 34)"``: what a calibration came from."""
    per = Counter(m.dataset or "-" for m in measures)
    return (f"{len(measures)} success trial{'s' * (len(measures) != 1)} ("
            + ", ".join(f"{k}: {n}" for k, n in sorted(per.items())) + ")")


def with_cutoffs(cfg: TaxonomyConfig, cut: dict[str, float]) -> TaxonomyConfig:
    """``cfg`` whose profile segments with the cut-offs ``cut`` per axis."""
    return replace(cfg, profile=replace(cfg.profile, ss_cutoff=dict(cut)))


def calibrate_trials(trials: Sequence[Trial], cfg: TaxonomyConfig, rule: str = DEFAULT_RULE,
                     tol: float = TOLERANCE, max_iterations: int = MAX_ITERATIONS
                     ) -> tuple[Calibration, list[TrialMeasures]]:
    """Thresholds, contact force and segmenter cut-offs for the success ``trials``.

    The fixed point: an axis's cut-off ``c`` must equal the taxonomy's ``ss_cutoff`` times
    the square of the threshold factor (:meth:`Calibration.factors`) its slopes give when
    segmented with ``c``. Each axis segments on its own, so each is solved on its own, in
    ``log c``: a plain step first (from the profile's cut-offs), then secant steps.

    Args:
        trials: the success trials.
        cfg: the taxonomy whose profile gives the first cut-offs.
        rule: the thresholds' rule (:data:`~rcbht_monitor.taxonomy.calibration.RULES`).
        tol: stop once every axis is consistent within this in its factor.
        max_iterations: stop after this many segmentations at the most (1: segment once
            with the profile's cut-offs).

    Returns:
        The calibration (with the cut-offs its slopes came from) and its measures.

    Raises:
        ValueError, CalibrationError: as :func:`~rcbht_monitor.taxonomy.calibration.calibrate`.
    """
    base = float(cfg.prim["ss_cutoff"])
    floor = cfg.profile.noise_floor  # the sensor's, in its units: kept as it is
    trials = [at_period(t, cfg.task.sample_period) for t in trials]
    x = {ax: math.log((cfg.profile.ss_cutoff or {}).get(ax, base)) for ax in cfg.axes}
    last: dict[str, tuple[float, float]] = {}  # axis -> previous (x, h)
    for k in range(1, max_iterations + 1):
        cut = {ax: math.exp(v) for ax, v in x.items()}
        measures = [measure(t, with_cutoffs(cfg, cut)) for t in trials]
        cal = propose(measures, cfg, rule)
        h = {ax: math.log(c) - x[ax] for ax, c in cutoffs(cal, base).items()}
        if max(abs(v) for v in h.values()) <= 2 * tol:  # cut-off ~ factor²: 2 tol in log
            return replace(cal, ss_cutoff=cut, noise_floor=floor, iterations=k), measures
        step = {ax: _step(x[ax], h[ax], last.get(ax)) for ax in cfg.axes}
        last = {ax: (x[ax], h[ax]) for ax in cfg.axes}
        x = {ax: x[ax] + step[ax] for ax in cfg.axes}
    return (replace(cal, ss_cutoff=cut, noise_floor=floor, iterations=max_iterations,
                    converged=False), measures)


def _step(x: float, h: float, prev: tuple[float, float] | None, limit: float = 3.0) -> float:
    """The secant step towards ``h(x) = 0`` from the previous point, else the plain step
    ``h`` (also when the secant step is longer than ``limit`` in log)."""
    if prev is not None and h != prev[1]:
        secant = -h * (x - prev[0]) / (h - prev[1])
        if abs(secant) <= limit:
            return secant
    return h
