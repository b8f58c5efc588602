"""Sensor-noise augmentation of the checkpoint classifiers' training set.

Why: many dev trials are noise-free simulations, and the label counts the classifiers decide on
are sensitive to sensor noise (a few extra small-gradient segments change a count). A model
trained only on them flips confident verdicts when the same trial arrives with a real sensor's
noise (issue #16: at 1 kHz or 500 Hz with 0.02 N / 0.002 N·m per sample, brought to the
task's 5 ms period by averaging).

What: each training trial is also encoded as ``copies`` noisy copies *at the task's sample
period*, gaussian noise added per sample and axis; copy ``k`` (1..copies) gets the standard
deviations ``k / copies`` times ``force_noise`` (forces) and ``moment_noise`` (moments), so the
copies span the levels from little noise to the largest expected. The defaults are the
issue's per-sample noise after the 5 ms averaging of a 500 Hz sensor (2.5 samples per period:
0.02 / sqrt(2.5) ~ 0.0126 N, rounded up to 0.015 N; 0.0015 N·m), which also covers the
noise of the REAL HIRO recordings at 200 Hz (~0.006-0.015 N, ~0.0002-0.0007 N·m) and a 1 kHz
sensor's after averaging (0.02 / sqrt(5) ~ 0.009 N). A copy keeps its trial's outcome,
states and times; only the wrench changes. The taxonomy rules do not change.

Copies are training rows only: a classifier's inner CV keeps every copy in its trial's fold
(:class:`~rcbht_monitor.learn.classifier.CheckpointClassifier` ``groups``), so neither the
hyper-parameter search nor the Platt calibration scores a trial whose copy it trained on. The
anytime model is not augmented (its prefix tables cost ~10x the checkpoint encoding).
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


@dataclass(frozen=True)
class NoiseAugment:
    """``copies`` noisy copies of every training trial (0: none); see the module doc."""

    copies: int = COPIES
    force_noise: float = FORCE_NOISE
    moment_noise: float = MOMENT_NOISE
    seed: int = 0

    def __post_init__(self) -> None:
        if int(self.copies) != self.copies or self.copies < 0:
            raise ValueError(f"copies must be a whole number >= 0, got {self.copies!r}")
        if not (self.force_noise >= 0 and self.moment_noise >= 0):
            raise ValueError("noise levels must be >= 0, got "
                             f"{self.force_noise!r} N and {self.moment_noise!r} N·m")

    def levels(self) -> list[tuple[float, float]]:
        """``(force_sd, moment_sd)`` of copy 1 .. copies."""
        return [(self.force_noise * k / self.copies, self.moment_noise * k / self.copies)
                for k in range(1, self.copies + 1)]

    def copies_of(self, trial: Trial, index: int = 0) -> list[Trial]:
        """The noisy copies of ``trial`` (``index``: its position in the training set, which
        seeds its noise with ``seed``); named ``<name>~noise<k>``."""
        import numpy as np

        out = []
        for k, (fsd, msd) in enumerate(self.levels(), start=1):
            rng = np.random.default_rng([self.seed, index, k])
            sd = np.array([fsd] * 3 + [msd] * 3)
            wrench = trial.wrench + rng.normal(0.0, 1.0, trial.wrench.shape) * sd
            out.append(replace(trial, name=f"{trial.name}~noise{k}", path=None, wrench=wrench,
                               warnings=[]))
        return out

    def to_dict(self) -> dict:
        return asdict(self)


def _encode_copies(aug: NoiseAugment, trial: Trial, index: int, cfg: TaxonomyConfig
                   ) -> list[EncodedTrial]:
    from rcbht_monitor.features.checkpoints import EncodedTrial

    return [EncodedTrial.of(c, cfg) for c in aug.copies_of(trial, index)]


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
