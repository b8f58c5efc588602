"""Gradient thresholds from data (``rcbht calibrate``): per axis, the four thresholds
``[pimp, bpos, mpos, spos]`` proposed from the slopes of a task's success trials.

**Which slopes.** The slopes of the *raw segments* (the ``segments`` layer the classifier
counts): where the growing-window segmenter closes a window depends on R² and on the
sum-of-squares cut-off (``ss_cutoff``: sums of squares below it count as 0, a perfect fit),
never on the gradient thresholds (:class:`~.primitives.AxisSegmenter`). The primitive
clean-up after labelling (label-run merging, duration pass) does depend on the thresholds; its
slopes are not used. The cut-off is in the axis's units squared (HIRO: 1e-4 N² or N²m²), so a
task at another force scale needs its own: the calibration scales it with the square of the
axis's threshold factor (:meth:`Calibration.factors`, :func:`cutoffs`) and segments again,
until cut-off and factor agree (a fixed point:
:func:`rcbht_monitor.features.calibration.calibrate_trials`). For a signal ``a`` times a
HIRO one the fixed point is the HIRO segmentation and thresholds ``a`` times HIRO's.

**Rules** (``c_k``: the share of a HIRO axis's raw-segment *time* -- the summed durations of
the segments -- with ``|slope| >= T_k`` under the HIRO ``online`` profile, measured on the HIRO
dev successes: :data:`HIRO_SHARES`):

- ``scale``: the HIRO ladder (:data:`HIRO_LADDER`) times one factor per axis, the geometric
  mean of the ``shares`` rule's ratios ``T_k / ladder_k`` of the three upper thresholds
  (:data:`SCALE_FROM`): the ladder's proportions (70 : 46 : 23 : 1) are kept, the shares only
  on average;
- ``shares``: each ``T_k`` is the duration-weighted ``1 - c_k`` quantile of the axis's
  ``|slope|``, so every label class keeps its HIRO share of the calibration trials' time.

**Why time, not count.** Sensor noise splits a quiet stretch into many short segments with
small noise slopes (a 500 Hz or 1 kHz sensor averaged to the task's period still leaves
noise on every sample, and the segmenter closes a window whenever R² drops); counted, those
segments dilute every share and pull every threshold down (the fixed point's cut-off, which
follows the thresholds, then lets even more noise segments through). The time they cover is
the quiet stretch's, noisy or not. Where the noise is large against the signal (a sensor
whose noise does not shrink with its forces), the noise segments' own slopes cover the quiet
time and raise the smallest threshold's quantile (spos): the ``scale`` rule's factor leaves
it out.

Both are equivariant: slopes ``a`` times larger give thresholds ``a`` times larger. The
contact force (:func:`contact_force`) is proposed the same way, from the peak first-contact
deviation of the success trials.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from .config import AXES, TaxonomyConfig
from .encoder import Encoder
from .task import Task

RULES = ("scale", "shares")
DEFAULT_RULE = RULES[0]
# The HIRO online profile (config/tasks/hiro_snap.yaml), the reference of both rules.
HIRO_LADDER: dict[str, tuple[float, float, float, float]] = {
    **{ax: (70.0, 46.0, 23.0, 1.0) for ax in ("Fx", "Fy", "Fz")},
    **{ax: (7.0, 4.6, 2.3, 0.1) for ax in ("Mx", "My", "Mz")},
}
# Share of the raw segments' time (summed durations) with |slope| >= pimp, bpos, mpos, spos of
# HIRO_LADDER, per axis, on the 64 HIRO dev success trials (SIM and REAL;
# `benchmarks/calibration.py --shares` prints them again).
HIRO_SHARES: dict[str, tuple[float, float, float, float]] = {
    "Fx": (0.01992, 0.04898, 0.1187, 0.7624),
    "Fy": (0.002238, 0.006341, 0.02379, 0.6066),
    "Fz": (0.02364, 0.04316, 0.1423, 0.7253),
    "Mx": (0.00267, 0.007096, 0.02589, 0.4447),
    "My": (0.02051, 0.03896, 0.09034, 0.6674),
    "Mz": (0.0001258, 0.0005928, 0.005691, 0.2635),
}
# The HIRO contact force (N) over the median peak first-contact deviation of the HIRO dev
# successes (features.prefix.contact_deviation; `benchmarks/calibration.py --shares`).
HIRO_CONTACT_SHARE = 0.07711
MIN_SEGMENTS = 50  # per axis: fewer slopes give no usable upper quantiles
# the scale rule's factor comes from the upper thresholds (pimp, bpos, mpos) only: spos sits in
# the noise floor (HIRO_SHARES' last column), where a noisier sensor's slopes move its
# quantile up (module doc)
SCALE_FROM = 3


class CalibrationError(ValueError):
    """Slopes that give no valid threshold set (too few, constant or quantised); names the
    axis."""


@dataclass(frozen=True)
class Calibration:
    """Proposed thresholds per axis, with what they were derived from."""

    rule: str
    thresholds: dict[str, tuple[float, float, float, float]]
    segments: dict[str, int]  # raw segments per axis used
    shares: dict[str, tuple[float, float, float, float]]  # |slope| >= T_k on those segments
    contact_force: float | None = None
    ss_cutoff: dict[str, float] | None = None  # the segmentation's cut-offs (fixed point)
    noise_floor: dict[str, float] | None = None  # the segmentation's noise floor (as given)
    iterations: int = 1  # segmentations until the fixed point
    converged: bool = True

    def factors(self, ladder: Mapping[str, Sequence[float]] | None = None) -> dict[str, float]:
        """Per axis, the geometric mean of ``thresholds / ladder`` (default: HIRO's)."""
        ladder = HIRO_LADDER if ladder is None else ladder
        return {ax: float(np.exp(np.mean(np.log(r)))) for ax, r in self.ratios(ladder).items()}

    def ratios(self, other: Mapping[str, Sequence[float]]) -> dict[str, np.ndarray]:
        """``thresholds / other`` per axis (e.g. against a published profile)."""
        return {ax: np.asarray(v) / np.asarray(other[ax], float)
                for ax, v in self.thresholds.items()}


def trial_segments(t: np.ndarray, wrench: np.ndarray, cfg: TaxonomyConfig
                   ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The slopes and durations (s) of a trial's raw segments per axis (the whole trial;
    independent of the profile's thresholds, see the module doc).

    Args:
        t, wrench: the trial's samples, at the task's period.
        cfg: the taxonomy whose profile segments them.
    """
    enc = Encoder(cfg)
    enc.push_block(t, wrench)
    opened = enc.open_segments()
    out = {}
    for ax in cfg.axes:
        segs = [p for p in enc.closed_segments(ax) + ([opened[ax]] if opened[ax] else [])
                if math.isfinite(p.gradient)]
        out[ax] = (np.array([p.gradient for p in segs], float),
                   np.array([p.t_end - p.t_start for p in segs], float))
    return out


def trial_slopes(t: np.ndarray, wrench: np.ndarray, cfg: TaxonomyConfig) -> dict[str, np.ndarray]:
    """The slopes of :func:`trial_segments` per axis."""
    return {ax: g for ax, (g, _) in trial_segments(t, wrench, cfg).items()}


def _weights(slopes: np.ndarray, weights: np.ndarray | None) -> np.ndarray:
    """``weights`` as floats (None: 1 each), checked against ``slopes``."""
    if weights is None:
        return np.ones(len(slopes))
    w = np.asarray(weights, float)
    if w.shape != np.shape(slopes) or not (w >= 0).all():
        raise ValueError(f"need one weight >= 0 per slope, got {w.shape} for "
                         f"{np.shape(slopes)}")
    return w


def exceedance(slopes: np.ndarray, thresholds: Sequence[float],
               weights: np.ndarray | None = None) -> np.ndarray:
    """The share of ``|slopes|`` at or above each threshold.

    Args:
        slopes: the segments' slopes.
        thresholds: the thresholds.
        weights: each slope's weight, e.g. its segment's duration (None: counted).
    """
    mag = np.abs(np.asarray(slopes, float))
    w = _weights(mag, weights)
    total = w.sum()
    return np.array([float(w[mag >= thr].sum() / total) if total > 0 else 0.0
                     for thr in thresholds])


def share_thresholds(slopes: np.ndarray, shares: Sequence[float],
                     weights: np.ndarray | None = None) -> np.ndarray:
    """The ``shares`` rule's thresholds: the ``1 - c`` quantile of ``|slopes|`` for each
    share ``c``.

    Args:
        slopes, weights: as :func:`exceedance`.
        shares: the shares ``c``.
    """
    mag = np.abs(np.asarray(slopes, float))
    w = _weights(mag, weights)
    if weights is None:
        return np.quantile(mag, 1.0 - np.asarray(shares, float))
    order = np.argsort(mag)
    m, w = mag[order], w[order]
    cum = (np.cumsum(w) - w / 2) / w.sum()  # the weighted mid-point of each sorted value
    return np.interp(1.0 - np.asarray(shares, float), cum, m)


def axis_thresholds(slopes: np.ndarray, rule: str, shares: Sequence[float],
                    ladder: Sequence[float], weights: np.ndarray | None = None) -> np.ndarray:
    """One axis's thresholds by a rule (module doc), not yet checked.

    Args:
        slopes, weights: as :func:`exceedance`.
        rule: one of :data:`RULES`.
        shares: the axis's reference shares.
        ladder: the axis's reference thresholds (the ``scale`` rule scales them).
    """
    q = share_thresholds(slopes, shares, weights)
    if rule == "shares":
        return q
    if rule == "scale":
        up = slice(0, SCALE_FROM)
        with np.errstate(divide="ignore"):
            factor = float(np.exp(np.mean(np.log(q[up] / np.asarray(ladder, float)[up]))))
        return factor * np.asarray(ladder, float)
    raise ValueError(f"unknown calibration rule {rule!r}; one of {RULES}")


def calibrate(slopes: Mapping[str, np.ndarray], rule: str = DEFAULT_RULE,
              shares: Mapping[str, Sequence[float]] | None = None,
              ladder: Mapping[str, Sequence[float]] | None = None,
              contact_peaks: Sequence[float] = (),
              durations: Mapping[str, np.ndarray] | None = None) -> Calibration:
    """Thresholds for every axis of ``slopes``.

    Args:
        slopes: raw-segment slopes of success trials, pooled per axis.
        rule: the thresholds' rule (:data:`RULES`).
        shares: the reference shares per axis (None: :data:`HIRO_SHARES`).
        ladder: the reference thresholds per axis (None: :data:`HIRO_LADDER`).
        contact_peaks: one per trial: a contact force too (none: no contact force).
        durations: the segments' durations, as ``slopes``: the shares are shares of time (as
            :data:`HIRO_SHARES`); None: of the segment count (``shares`` must then be count
            shares).

    Raises:
        ValueError: an unknown rule, or an axis without reference shares.
        CalibrationError: an axis with fewer than :data:`MIN_SEGMENTS` slopes, or whose
            thresholds are not four decreasing positive numbers (a constant or quantised
            signal).
    """
    if rule not in RULES:
        raise ValueError(f"unknown calibration rule {rule!r}; one of {RULES}")
    shares = HIRO_SHARES if shares is None else shares
    ladder = HIRO_LADDER if ladder is None else ladder
    out, counts, got = {}, {}, {}
    for ax, g in slopes.items():
        if ax not in shares or ax not in ladder:
            raise ValueError(f"axis {ax}: no reference shares (known: {sorted(shares)})")
        g = np.asarray(g, float)
        if len(g) < MIN_SEGMENTS:
            raise CalibrationError(f"axis {ax}: {len(g)} segments, at least {MIN_SEGMENTS} "
                                   "are needed (more or longer success trials)")
        w = None if durations is None else np.asarray(durations[ax], float)
        thr = axis_thresholds(g, rule, shares[ax], ladder[ax], w)
        if not (np.isfinite(thr).all() and thr[3] > 0 and (np.diff(thr) < 0).all()):
            raise CalibrationError(
                f"axis {ax}: the slopes give thresholds {[float(v) for v in thr]}, not four "
                "decreasing positive numbers (is the axis constant or quantised?)")
        out[ax] = tuple(float(v) for v in thr)
        counts[ax] = len(g)
        got[ax] = tuple(float(v) for v in exceedance(g, thr, w))
    force = contact_force(contact_peaks) if len(contact_peaks) else None
    return Calibration(rule, out, counts, got, force)


def cutoffs(cal: Calibration, base: float) -> dict[str, float]:
    """The segmenter's cut-off per axis for ``cal``: ``base`` (HIRO's) times the square of
    the axis's threshold factor against the HIRO ladder."""
    return {ax: base * f * f for ax, f in cal.factors().items()}


def contact_force(peaks: Sequence[float], share: float = HIRO_CONTACT_SHARE) -> float:
    """The first-contact force: ``share`` of the median peak contact deviation of the
    success trials (HIRO's ratio by default).

    Raises:
        CalibrationError: no positive peak.
    """
    p = np.asarray(peaks, float)
    p = p[np.isfinite(p)]
    med = float(np.median(p)) if len(p) else 0.0
    if not med > 0:
        raise CalibrationError("the success trials' forces never leave their start level: "
                               "no contact force can be proposed")
    return share * med


def pool(per_trial: Sequence[Mapping[str, np.ndarray]],
         axes: Sequence[str] = AXES) -> dict[str, np.ndarray]:
    """Per-trial slopes (:func:`trial_slopes`) pooled per axis."""
    return {ax: np.concatenate([s[ax] for s in per_trial]) if per_trial else np.zeros(0)
            for ax in axes}


# ------------------------------------------------------------------------ the task file copy

PROFILE = "calibrated"  # the profile a calibrated copy adds (and makes its default)


def number(v: float) -> str:
    """``v`` to 4 significant digits as a YAML float (always with a dot: ``1.0e-05``)."""
    text = f"{float(v):.4g}"
    mantissa, _, exp = text.partition("e")
    if "." not in mantissa:
        mantissa += ".0"
    return mantissa + (f"e{exp}" if exp else "")


def _flow(value: object) -> str:
    return yaml.safe_dump(value, default_flow_style=True, allow_unicode=True,
                          width=10**6).strip().removesuffix("...").strip()


def _block(value: object, indent: int) -> list[str]:
    text = yaml.safe_dump(value, sort_keys=False, default_flow_style=None,
                          allow_unicode=True, width=90)
    return [" " * indent + line if line else line for line in text.splitlines()]


def calibrated_task_text(task: Task, cal: Calibration, source: str, trials: str,
                         profile: str = PROFILE, notes: Sequence[str] = ()) -> str:
    """A copy of ``task`` as YAML with ``cal``'s thresholds as a profile (its default one)
    and, if proposed, its contact force; the other profiles are kept.

    Args:
        task: the task.
        cal: the calibration.
        source: names the task file it was made from (in comments and the profile's
            description).
        trials: names the calibration trials (likewise).
        profile: the new profile's name.
        notes: comment lines after the head (e.g. the check's table).
    """
    rule_doc = {"shares": "each threshold at the |slope| quantile that gives its label class "
                          "the share of the segments' time it has in the HIRO online profile",
                "scale": "the HIRO online ladder (70:46:23:1) times one factor per axis, "
                         "matched to the HIRO label shares of time on average (the geometric "
                         "mean over pimp, bpos and mpos)"}
    head = (f"Calibrated copy of {source}, written by `rcbht calibrate --rule {cal.rule}`. "
            f"Profile '{profile}' (the default here): gradient thresholds from the "
            f"raw-segment slopes of {trials}. Rule '{cal.rule}': {rule_doc[cal.rule]} "
            "(docs/tasks.md, \"Calibrating the thresholds\"). The other profiles are the "
            "source's, not calibrated.")
    lines = [*_comment(head, 0), *(f"# {n}".rstrip() for n in notes),
             f"schema: {_flow('rcbht.task/1')}",
             f"name: {_flow(task.name)}"]
    if task.description:
        lines += ["description: >-", *_wrap(task.description, 2)]
    lines += [f"states: {_flow(list(task.states))}",
              f"end_states: {_flow(list(task.end_states))}",
              f"sample_period: {task.sample_period!r}",
              "topics:", *(f"  {k}: {_flow(v)}" for k, v in task.topics.items()),
              f"idle_timeout: {task.idle_timeout!r}"]
    force = task.contact_force if cal.contact_force is None else cal.contact_force
    how = ("calibrated: HIRO's share of the success trials' median peak deviation"
           if cal.contact_force is not None else "the source's")
    lines += [*_comment("first-contact force (N) that labels the anytime model's training "
                        f"prefixes ({how})", 0), f"contact_force: {number(force)}",
              f"default_profile: {_flow(profile)}", "profiles:", f"  {profile}:",
              "    description: >-",
              *_wrap(f"Calibrated by rcbht calibrate, rule '{cal.rule}', from {trials}.", 6),
              "    # per axis [pimp, bpos, mpos, spos]; comment: raw segments used, and the",
              "    # share of them at or above each threshold",
              "    thresholds:"]
    for ax, thr in cal.thresholds.items():
        got = " ".join(f"{100 * c:.1f}%" for c in cal.shares[ax])
        lines.append(f"      {ax}: [{', '.join(number(v) for v in thr)}]"
                     f"  # {cal.segments[ax]} segments; {got}")
    if cal.ss_cutoff:
        state = "a fixed point" if cal.converged else "NOT converged"
        lines += [*_comment("the segmenter's sum-of-squares cut-off per axis: the taxonomy's "
                            "ss_cutoff times the square of the axis's threshold factor against "
                            f"HIRO's ({state} after {cal.iterations} segmentation(s))", 4),
                  "    ss_cutoff: {" + ", ".join(f"{ax}: {number(v)}"
                                                 for ax, v in cal.ss_cutoff.items()) + "}"]
    if cal.noise_floor:
        lines += [*_comment("the segmenter's noise floor per axis, the source profile's (a "
                            "property of the sensor, not calibrated)", 4),
                  "    noise_floor: {" + ", ".join(f"{ax}: {number(v)}"
                                                   for ax, v in cal.noise_floor.items()) + "}"]
    for name, prof in task.profiles.items():
        if name != profile:
            lines += _block({name: prof}, 2)
    return "\n".join(lines) + "\n"


def _comment(text: str, indent: int) -> list[str]:
    return [line.replace(" " * indent, " " * indent + "# ", 1)
            for line in _wrap(text, indent, 92)]


def _wrap(text: str, indent: int, width: int = 94) -> list[str]:
    return textwrap.wrap(" ".join(text.split()), width - indent, initial_indent=" " * indent,
                         subsequent_indent=" " * indent, break_on_hyphens=False)


def scaled(cal: Calibration, factor: float) -> Calibration:
    """``cal`` with every threshold times ``factor`` (and its cut-offs times its square)."""
    return replace(cal, thresholds={ax: tuple(factor * v for v in thr)
                                    for ax, thr in cal.thresholds.items()},
                   ss_cutoff=None if cal.ss_cutoff is None else
                   {ax: factor * factor * v for ax, v in cal.ss_cutoff.items()})


def calibrated_config(task: Task, cal: Calibration, folder: Path) -> TaxonomyConfig:
    """The configuration of the task file :func:`write_calibrated_task` writes for ``cal``
    (written to a new file in ``folder`` and read back)."""
    from .config import load_config
    from .task import load_task

    path = folder / f"calibrated-{len(list(folder.iterdir()))}.yaml"
    path.write_text(calibrated_task_text(task, cal, Path(task.path or "task").name, "-"))
    return load_config(None, load_task(path))


def write_calibrated_task(out: Path, task: Task, cal: Calibration, source: str,
                          trials: str, notes: Sequence[str] = ()) -> None:
    """Write :func:`calibrated_task_text` to ``out`` only once it loads as every command and
    node will read it (else nothing is written).

    Args:
        out: the task file to write.
        task, cal, source, trials, notes: as :func:`calibrated_task_text`.

    Raises:
        TaskError, ValueError: the calibrated task does not load.
    """
    from .config import load_config
    from .task import load_task

    tmp = out.with_name(f".{out.name}.tmp")
    try:
        tmp.write_text(calibrated_task_text(task, cal, source, trials, notes=notes))
        load_config(None, load_task(tmp))
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
