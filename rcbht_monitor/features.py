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
from itertools import chain
from operator import attrgetter
from typing import Any

import numpy as np

from .taxonomy.encoder import STATES, Encoding
from .taxonomy.windows import (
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


# the time span of an element of each layer (an LLB spans the extremes of its four times)
_TIMES = {"segments": attrgetter("t_start", "t_end"), "primitives": attrgetter("t_start", "t_end"),
          "composites": attrgetter("t1_start", "t2_end"),
          "behaviors": attrgetter("t1_start", "t1_end", "t2_start", "t2_end")}
_LABEL = attrgetter("label")
# label -> column of the layer's counts; any other label -> -1
_COLUMNS = {layer: {lab: j for j, lab in enumerate(labels)}
            for layer, labels in LAYER_LABELS.items()}
_COUNTERS = {"segments": count_primitives, "primitives": count_primitives,
             "composites": count_composites, "behaviors": count_behaviors}


def _columns(rows: list, getter, width: int) -> np.ndarray:
    """The ``width`` values ``getter`` reads off every row: shape (len(rows), width)."""
    flat = np.fromiter(chain.from_iterable(map(getter, rows)), float, width * len(rows))
    return flat.reshape(len(rows), width)


def in_window(s: np.ndarray, e: np.ndarray, w0, w1) -> np.ndarray:
    """Window membership (see the module doc): overlap, or a zero-length element where it
    lies. Broadcasts: ``w0``/``w1`` of shape (windows, 1) give a (windows, rows) mask."""
    return np.where(e <= s, (w0 <= s) & (s <= w1), (s < w1) & (e > w0))


def layer_spans(lay, layer: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Starts, ends and label indices (-1: a label outside the layer's list) of one axis's
    elements of ``layer`` (``lay``: its :class:`~.taxonomy.encoder.AxisLayers`)."""
    rows = getattr(lay, layer)
    times = _columns(rows, _TIMES[layer], 4 if layer == "behaviors" else 2)
    cols = _COLUMNS[layer]
    labels = np.fromiter((cols.get(lab, -1) for lab in map(_LABEL, rows)), int, len(rows))
    if layer == "behaviors":
        return times.min(axis=1), times.max(axis=1), labels
    return times[:, 0], times[:, 1], labels


def state_windows(enc: Encoding) -> dict[str, tuple[float, float]]:
    """``state -> [start, end]`` of the states in the encoding (each ends where the next
    starts, the last at the end of the data; states starting after the data are left out)."""
    out: dict[str, tuple[float, float]] = {}
    states = enc.states or [(STATES[0], enc.t_start)]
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
    Approach..Mating, zeros for a state not reached yet).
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

    def names(self, axes: Iterable[str]) -> list[str]:
        """Feature names, ``[state:]layer:axis:label``."""
        block = self._block_names(list(axes))
        if self.window != "per_state":
            return block
        return [f"{st}:{n}" for st in STATES for n in block]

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
                               for st in STATES])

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


def _windows(enc: Encoding, windows: dict[str, tuple[float, float]]) -> dict[str, dict]:
    """Counts of every layer and the signal range, per axis, for each named window (the
    rows of every axis and layer counted in all windows at once: :mod:`~.taxonomy.windows`)."""
    names = list(windows)
    w0 = [float(windows[n][0]) for n in names]
    w1 = [float(windows[n][1]) for n in names]
    axes = list(enc.axes.values())
    counts = {layer: [[[0] * len(labels) for _ in axes] for _ in names]
              for layer, labels in LAYER_LABELS.items()}
    for layer, count in _COUNTERS.items():
        for a, lay in enumerate(axes):
            count(getattr(lay, layer), _COLUMNS[layer], w0, w1,
                  [per_axis[a] for per_axis in counts[layer]])
    ranges = [segment_ranges(lay.segments, w0, w1) for lay in axes]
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
    return {"schema": "rcbht.summary/1", "axes": list(enc.axes),
            "last_state": list(states)[-1], "hlb": list(enc.hlb), "windows": windows}
