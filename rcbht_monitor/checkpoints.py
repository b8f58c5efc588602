"""Checkpoints: where a trial gets a verdict, and the encoding the verdict is computed from.

A trial gets a verdict at the end of every controller state it reached (``approach``,
``rotation``, ``insertion``, ``mating``) and at its end (``end``). A state ends when the next
one starts or when the data ends, so the state still running at the end of the trial gets its
verdict then. A state is *reached* when it starts strictly before the last sample; start times
beyond the data (most SIM failures) are never reached. Each checkpoint's encoding is the
encoding of the trial *up to* that checkpoint (samples before the next state's start), exactly
what the streaming encoder holds online at that moment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .taxonomy.config import TaxonomyConfig
from .taxonomy.encoder import STATES, Encoding, encode
from .trials import Trial

CHECKPOINTS = (*STATES, "end")


@dataclass
class Checkpoint:
    """One verdict point: the state window ``[start, end]`` and the prefix encoding."""

    name: str
    start: float
    end: float
    encoding: Encoding
    n_samples: int


def trial_checkpoints(trial: Trial, config: TaxonomyConfig) -> list[Checkpoint]:
    """The checkpoints of a trial in time order, the ``end`` checkpoint last."""
    states = trial.reached_states()
    full = encode(trial.t, trial.wrench, states, config=config)
    out = []
    for j, (name, start) in enumerate(states):
        if j + 1 < len(states):
            end = states[j + 1][1]
            n = int(np.searchsorted(trial.t, end, side="left"))
            enc = encode(trial.t[:n], trial.wrench[:n], states[:j + 1], config=config)
        else:
            end, n, enc = trial.t_end, len(trial.t), full
        out.append(Checkpoint(name, start, end, enc, n))
    out.append(Checkpoint("end", float(trial.t[0]), trial.t_end, full, len(trial.t)))
    return out
