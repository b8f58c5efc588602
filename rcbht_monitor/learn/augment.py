"""Sensor-noise augmentation of the checkpoint classifiers' training set.

Why: many dev trials are noise-free simulations, and the label counts the classifiers decide on
are sensitive to sensor noise (noise turns a flat stretch into dozens of short constant
segments, and moves a few small-gradient labels). A model trained on them alone flips
confident verdicts when the same trial arrives from a real sensor (issue #16: at 1 kHz or
500 Hz with 0.02 N / 0.002 N·m per sample, averaged to the task's 5 ms period), mostly at the
first checkpoint of successes. A faster sensor's stream also differs without noise: the mean
of a period's samples is a box average, which rounds the one-sample peaks of a 200 Hz
recording (a contact spike's range drops by ~10 %).

What: each training trial is also encoded as ``2 * copies`` noisy copies, the same trial with
other wrench samples (outcome, states and times unchanged; the taxonomy rules do not change):

- ``copies`` *at the task's period*: gaussian noise on every sample, copy ``k`` (1..copies)
  at ``k / copies`` of ``force_noise`` / ``moment_noise`` (default 0.015 N / 0.0015 N·m: the
  issue's 0.02 N / 0.002 N·m after the averaging of a 500 Hz sensor, 0.02 / sqrt(2.5) ~
  0.013 N, rounded up; it covers the REAL HIRO sensor at 200 Hz, ~0.006-0.015 N and
  ~0.0002-0.0007 N·m);
- ``copies`` *as a faster sensor records it* (when ``rates``): the trial at
  ``rates[k % len(rates)]`` Hz (:func:`~rcbht_monitor.io.synthetic.at_rate`: interpolated,
  ``k / copies`` of ``sensor_force_noise`` / ``sensor_moment_noise`` per sensor sample),
  brought to the period as the segmenter does (:func:`~rcbht_monitor.io.trials.at_period`).

Each copy's noise is seeded by ``(seed, trial index, copy)``. The copies of a trial weigh
``weight`` together in the SVM and Platt fits (default 1: as much as the trial itself; None:
1 each), so the recorded trials keep deciding the boundary between clean cases and the copies
only teach the model which label-count changes noise makes (unweighted copies raised the
false alarms on clean successes in CV). Copies are training rows only: a
classifier's inner CV keeps every copy in its trial's fold
(:class:`~rcbht_monitor.learn.classifier.CheckpointClassifier` ``groups``), so neither the
hyper-parameter search nor the Platt calibration scores a trial whose copy it trained on. The
anytime and failure-pattern models are not augmented (the anytime prefix tables cost ~10x the
checkpoint encoding). Training with the default copies took 2 min 50 s instead of 42 s on the
374 dev trials (`rcbht train --no-anytime`, 2 shared cores; mostly the sensor copies'
resampling); the anytime model's prefix tables cost the same as without copies.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # light at import: the CLI reads the defaults below for its help
    from rcbht_monitor.features.checkpoints import EncodedTrial
    from rcbht_monitor.io.trials import Trial
    from rcbht_monitor.taxonomy.config import TaxonomyConfig

COPIES = 4
FORCE_NOISE, MOMENT_NOISE = 0.015, 0.0015  # N, N·m per sample at the task's period
SENSOR_FORCE_NOISE, SENSOR_MOMENT_NOISE = 0.02, 0.002  # N, N·m per sample of a faster sensor
RATES = (1000.0, 500.0)  # Hz: the faster sensors simulated
WEIGHT: float | None = 1.0  # the copies of a trial weigh this much together (None: 1 each)


@dataclass(frozen=True)
class NoiseAugment:
    """``copies`` noisy copies of every training trial at the task's period and as many at
    faster sensor ``rates`` (none when empty; 0 copies: no augmentation); see the module
    doc."""

    copies: int = COPIES
    force_noise: float = FORCE_NOISE
    moment_noise: float = MOMENT_NOISE
    rates: tuple[float, ...] = RATES
    sensor_force_noise: float = SENSOR_FORCE_NOISE
    sensor_moment_noise: float = SENSOR_MOMENT_NOISE
    weight: float | None = WEIGHT
    seed: int = 0

    def __post_init__(self) -> None:
        if int(self.copies) != self.copies or self.copies < 0:
            raise ValueError(f"copies must be a whole number >= 0, got {self.copies!r}")
        levels = (self.force_noise, self.moment_noise, self.sensor_force_noise,
                  self.sensor_moment_noise)
        if not all(v >= 0 for v in levels):
            raise ValueError(f"noise levels must be >= 0, got {levels}")
        if self.weight is not None and not self.weight > 0:
            raise ValueError(f"weight must be > 0 or None, got {self.weight!r}")
        if not all(r > 0 for r in self.rates):
            raise ValueError(f"sensor rates must be > 0 Hz, got {self.rates}")
        object.__setattr__(self, "rates", tuple(float(r) for r in self.rates))

    def levels(self) -> list[tuple[float, float]]:
        """``(force_sd, moment_sd)`` of copy 1 .. copies at the task's period."""
        return [(self.force_noise * k / self.copies, self.moment_noise * k / self.copies)
                for k in range(1, self.copies + 1)]

    def copies_of(self, trial: Trial, index: int = 0, period: float | None = None
                  ) -> list[Trial]:
        """The noisy copies of ``trial`` (at the sample ``period``, default its own;
        ``index``: its position in the training set, which seeds their noise with ``seed``):
        ``<name>~noise<k>`` at the period, then ``<name>~<rate>Hz<k>`` (at the period too)."""
        import numpy as np

        from rcbht_monitor.io.synthetic import at_rate, with_noise
        from rcbht_monitor.io.trials import at_period

        period = period or trial.period
        out = []
        for k, (fsd, msd) in enumerate(self.levels(), start=1):
            out.append(with_noise(trial, fsd, msd, np.random.default_rng([self.seed, index, k]),
                                  f"{trial.name}~noise{k}"))
        for k in range(1, self.copies + 1) if self.rates else ():
            rate = self.rates[k % len(self.rates)]
            seed = int(np.random.SeedSequence([self.seed, index, k, 1]).generate_state(1)[0])
            z = at_rate(trial, rate, seed, self.sensor_force_noise * k / self.copies,
                        self.sensor_moment_noise * k / self.copies)
            z = replace(z, name=f"{trial.name}~{rate:g}Hz{k}", dataset=trial.dataset,
                        failure_class=trial.failure_class)
            out.append(at_period(z, period) if period else z)
        return out

    def to_dict(self) -> dict:
        return {**asdict(self), "rates": list(self.rates)}


def _encode_copies(aug: NoiseAugment, trial: Trial, index: int, cfg: TaxonomyConfig
                   ) -> list[EncodedTrial]:
    from rcbht_monitor.features.checkpoints import EncodedTrial

    return [EncodedTrial.of(c, cfg) for c in aug.copies_of(trial, index,
                                                           cfg.task.sample_period)]


def augmented(encoded: Sequence[EncodedTrial], cfg: TaxonomyConfig, aug: NoiseAugment,
              n_jobs: int = 1) -> tuple[list[EncodedTrial], list[int]]:
    """The encoded noisy copies of every trial of ``encoded`` (checkpoints only, no prefix
    tables) and, for each, the index in ``encoded`` of the trial it copies (its group)."""
    from rcbht_monitor.io.trials import at_period

    if not aug.copies:
        return [], []
    trials = [at_period(e.trial, cfg.task.sample_period) for e in encoded]
    if n_jobs == 1 or len(trials) < 2:
        per = [_encode_copies(aug, t, i, cfg) for i, t in enumerate(trials)]
    else:
        import joblib

        per = joblib.Parallel(n_jobs=n_jobs)(
            joblib.delayed(_encode_copies)(aug, t, i, cfg) for i, t in enumerate(trials))
    copies = [c for cs in per for c in cs]
    groups = [i for i, cs in enumerate(per) for _ in cs]
    return copies, groups
