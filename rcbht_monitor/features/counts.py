"""Feature vectors: label counts per layer and axis over a time window (thesis §3.1).

Label order per layer is the thesis's Table 3.1 order, i.e. the original's label codes:
primitives ``bpos mpos spos bneg mneg sneg cons pimp nimp`` (9), motion composites
``a i d k pc nc c`` (7), low-level behaviours ``FX CT PS PL AL SH N`` (7). Axis order
``Fx Fy Fz Mx My Mz``; layers are concatenated in the order asked for.

**Window membership.** An element (segment, primitive, MC or LLB) counts in a window
``[w0, w1]`` when its time span overlaps it: ``start < w1 and end > w0`` (an element of zero
length counts where it lies). An element that straddles a state boundary therefore counts in
both states, as in the original's high-level layer. Features of a checkpoint are always taken
from the encoding of the trial *up to that checkpoint* (the prefix), never from a later one, so
online and offline features are the same numbers.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rcbht_monitor.taxonomy.encoder import Encoding
from rcbht_monitor.taxonomy.windows import (
    count_behaviors,
    count_composites,
    count_primitives,
    segment_ranges,
)

LAYER_LABELS: dict[str, tuple[str, ...]] = {
    "segments": ("bpos", "mpos", "spos", "bneg", "mneg", "sneg", "cons", "pimp", "nimp"),
    "primitives": ("bpos", "mpos", "spos", "bneg", "mneg", "sneg", "cons", "pimp", "nimp"),
    "composites": ("a", "i", "d", "k", "pc", "nc", "c"),
    "behaviors": ("FX", "CT", "PS", "PL", "AL", "SH", "N"),
}
NORMALISATIONS = ("count", "rate", "share")
WINDOWS = ("state", "trial", "per_state")


# label -> column of the layer's counts; any other label -> -1
_COLUMNS = {layer: {lab: j for j, lab in enumerate(labels)}
            for layer, labels in LAYER_LABELS.items()}
_COUNTERS = {"segments": count_primitives, "primitives": count_primitives,
             "composites": count_composites, "behaviors": count_behaviors}


def state_windows(enc: Encoding) -> dict[str, tuple[float, float]]:
    """``state -> [start, end]`` of the states in the encoding (each ends where the next
    starts, the last at the end of the data; states starting after the data are left out)."""
    out: dict[str, tuple[float, float]] = {}
    states = enc.states or [(enc.task_states[0], enc.t_start)]
    for j, (name, start) in enumerate(states):
        end = states[j + 1][1] if j + 1 < len(states) else enc.t_end
        start, end = max(start, enc.t_start), min(end, enc.t_end)
        if start < enc.t_end or (start == end == enc.t_end and j == 0):
            out[name] = (start, max(start, end))
    if not out:  # every state starts at or after the last sample: one window for all of it
        out[states[0][0]] = (enc.t_start, enc.t_end)
    return out


@dataclass(frozen=True)
class FeatureSpec:
    """Which layers to count, over which window, and how to normalise the counts.

    ``window``: ``state`` (the last state of the encoding: the one a checkpoint closes),
    ``trial`` (everything encoded so far), or ``per_state`` (one block per controller state,
    the task's states in order, zeros for a state not reached yet).
    ``normalise``: ``count`` (raw counts, the thesis), ``rate`` (counts per second of the
    window) or ``share`` (counts divided by the axis's total in that layer and window).
    ``extras`` adds, per axis and window, the signal range of the primitives (max - min of
    their line values).
    """

    layers: tuple[str, ...] = ("segments",)
    window: str = "state"
    normalise: str = "count"
    extras: bool = False

    def __post_init__(self) -> None:
        bad = [la for la in self.layers if la not in LAYER_LABELS]
        if bad or not self.layers:
            raise ValueError(f"unknown feature layers {bad}; choose from {list(LAYER_LABELS)}")
        if self.window not in WINDOWS:
            raise ValueError(f"window must be one of {WINDOWS}, got {self.window!r}")
        if self.normalise not in NORMALISATIONS:
            raise ValueError(f"normalise must be one of {NORMALISATIONS}, got {self.normalise!r}")

    def _block_names(self, axes: list[str]) -> list[str]:
        out = [f"{layer}:{ax}:{lab}" for layer in self.layers for ax in axes
               for lab in LAYER_LABELS[layer]]
        if self.extras:
            out += [f"range:{ax}" for ax in axes]
        return out

    def names(self, axes: Iterable[str], states: Iterable[str]) -> list[str]:
        """Feature names, ``[state:]layer:axis:label`` (``states``: the task's)."""
        block = self._block_names(list(axes))
        if self.window != "per_state":
            return block
        return [f"{st}:{n}" for st in states for n in block]

    def _block(self, window: dict[str, Any]) -> np.ndarray:
        parts = []
        for layer in self.layers:
            counts = np.asarray(window["counts"][layer], float)
            if self.normalise == "rate":
                counts = counts / max(window["duration"], 1e-3)
            elif self.normalise == "share":
                counts = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1.0)
            parts.append(counts.ravel())
        if self.extras:
            parts.append(np.asarray(window["range"], float))
        return np.concatenate(parts)

    def from_summary(self, summary: dict[str, Any]) -> np.ndarray:
        """The feature vector from a :func:`summarise` result (what the monitor node gets)."""
        windows = summary["windows"]
        if self.window == "trial":
            return self._block(windows["trial"])
        if self.window == "state":
            return self._block(windows[summary["last_state"]])
        size = len(self._block_names(summary["axes"]))
        return np.concatenate([self._block(windows[st]) if st in windows else np.zeros(size)
                               for st in summary["states"]])

    def vector(self, enc: Encoding) -> np.ndarray:
        """The feature vector of an encoding (of a whole trial or of a prefix)."""
        return self.from_summary(summarise(enc))

    def to_dict(self) -> dict:
        return {"layers": list(self.layers), "window": self.window,
                "normalise": self.normalise, "extras": self.extras}

    @classmethod
    def from_dict(cls, d: dict) -> FeatureSpec:
        return cls(tuple(d["layers"]), d.get("window", "state"), d.get("normalise", "count"),
                   bool(d.get("extras", False)))


def window_counts(enc: Encoding, layers: Iterable[str], w0: list[float], w1: list[float]
                  ) -> tuple[dict[str, list[list[list[int]]]], list[list[float]]]:
    """Label counts and signal range in many windows, every axis's rows counted in all
    windows at once (compiled loops: :mod:`~.taxonomy.windows`).

    Args:
        enc: the encoding.
        layers: the layers counted.
        w0, w1: the windows' start and end times: window ``k`` is ``[w0[k], w1[k]]``.

    Returns:
        The label counts of ``layers`` (``[layer][window][axis][label]``) and the segments'
        signal range (``[axis][window]``).
    """
    axes = list(enc.axes.values())
    counts = {}
    for layer in layers:
        count, cols = _COUNTERS[layer], _COLUMNS[layer]
        counts[layer] = [[[0] * len(cols) for _ in axes] for _ in w0]
        for a, lay in enumerate(axes):
            count(getattr(lay, layer), cols, w0, w1, [per_axis[a] for per_axis in counts[layer]])
    return counts, [segment_ranges(lay.segments, w0, w1) for lay in axes]


def _windows(enc: Encoding, windows: dict[str, tuple[float, float]]) -> dict[str, dict]:
    """Counts of every layer and the signal range, per axis, for each named window."""
    names = list(windows)
    w0 = [float(windows[n][0]) for n in names]
    w1 = [float(windows[n][1]) for n in names]
    counts, ranges = window_counts(enc, LAYER_LABELS, w0, w1)
    return {n: {"start": w0[k], "end": w1[k], "duration": w1[k] - w0[k],
                "range": [r[k] for r in ranges],
                "counts": {layer: counts[layer][k] for layer in LAYER_LABELS}}
            for k, n in enumerate(names)}


def summarise(enc: Encoding) -> dict[str, Any]:
    """Label counts of every layer per axis, and the signal range per axis, for the whole
    encoding and for each state window: everything a :class:`FeatureSpec` needs, as plain
    JSON types (schema ``rcbht.summary/1``, the payload of ``rcbht/state_summary``)."""
    states = state_windows(enc)
    windows = _windows(enc, {"trial": (enc.t_start, enc.t_end), **states})
    return {"schema": "rcbht.summary/1", "axes": list(enc.axes), "states": list(enc.task_states),
            "last_state": list(states)[-1], "hlb": list(enc.hlb), "windows": windows}
