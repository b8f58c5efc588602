"""Bundles that decide with other thresholds (uncertain or confident on purpose)."""

from __future__ import annotations

import copy
import dataclasses

from rcbht_monitor.learn.bundle import ModelBundle
from rcbht_monitor.learn.uncertainty import CheckpointDecision


def with_thresholds(bundle: ModelBundle, fail: float | None = None,
                    novelty: float | None = None, anytime: bool = False) -> ModelBundle:
    """A copy of ``bundle`` whose every checkpoint has these thresholds (None: its own);
    without its anytime model unless ``anytime``."""
    out = copy.copy(bundle)
    out.decisions = {}
    for name, d in bundle.decisions.items():
        thr = CheckpointDecision(d.decision.fail_threshold if fail is None else fail,
                                 d.decision.novelty_threshold if novelty is None else novelty)
        out.decisions[name] = dataclasses.replace(d, decision=thr)
    out.anytime = bundle.anytime if anytime else None
    out.meta = copy.deepcopy(bundle.meta)
    out.meta["decision"]["thresholds"] = {c: d.decision.to_dict()
                                          for c, d in out.decisions.items()}
    return out
