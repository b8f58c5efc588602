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

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass
from itertools import chain
from operator import attrgetter, is_
from typing import Any

import numpy as np

from .taxonomy.encoder import STATES, Encoding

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
_EXTREMES = attrgetter("max", "min")
# label -> column of the layer's counts; any other label -> -1
_COLUMN = {layer: defaultdict(lambda: -1, {lab: j for j, lab in enumerate(labels)})
           for layer, labels in LAYER_LABELS.items()}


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
    return _spans(_table(getattr(lay, layer), layer), layer)


def _spans(table: tuple, layer: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    times, labels = table[0], table[1]
    if layer == "behaviors":
        return times.min(axis=1), times.max(axis=1), labels
    return times[:, 0], times[:, 1], labels


def _table(rows: list, layer: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The times (2 per row, 4 for LLBs) and label indices of a layer's rows, and for
    segments their line values' (max, min)."""
    times = _columns(rows, _TIMES[layer], 4 if layer == "behaviors" else 2)
    labels = np.fromiter(map(_COLUMN[layer].__getitem__, map(_LABEL, rows)), int, len(rows))
    extremes = _columns(rows, _EXTREMES, 2) if layer == "segments" else None
    return times, labels, extremes


def _same_leading(rows: list, old: list) -> int:
    """How many leading ``rows`` are the very objects of ``old`` (compared in C)."""
    n = min(len(rows), len(old))
    return [*map(is_, rows[:n], old[:n]), False].index(False)


class SpanCache:
    """The row tables of one trial's earlier encodings, per axis and layer, so that a later
    encoding reads only its new rows: the composer's closed segments and settled primitives
    are the same objects from one checkpoint to the next (and are never modified; the MC and
    LLB rows are rebuilt every time, so those layers are always read whole)."""

    LAYERS = ("segments", "primitives")

    def __init__(self) -> None:
        self._kept: dict[tuple[str, str], tuple[list, tuple]] = {}

    def table(self, axis: str, rows: list, layer: str
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """:func:`_table` of an axis's ``rows`` of ``layer``: the kept part for its leading
        rows that are the same objects as last time, the rest read now."""
        if layer not in self.LAYERS:
            return _table(rows, layer)
        old, kept = self._kept.get((axis, layer), ([], None))
        k = _same_leading(rows, old)
        new = _table(rows[k:], layer)
        out = new if not k else tuple(None if n is None else np.concatenate([o[:k], n])
                                      for o, n in zip(kept, new))
        self._kept[(axis, layer)] = (list(rows), out)
        return out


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


def _windows(enc: Encoding, windows: dict[str, tuple[float, float]],
             cache: SpanCache | None = None) -> dict[str, dict]:
    """Counts of every layer and the signal range, per axis, for each named window.

    Every element of every axis and layer gets one column number (layer, axis, label), so
    one window mask and one ``bincount`` count them all. ``cache``: the row tables of the
    same trial's earlier encodings (see :class:`SpanCache`)."""
    names = list(windows)
    bounds = np.array([windows[n] for n in names], float).reshape(-1, 2)
    n_axes = len(enc.axes)
    starts, ends, cols, extremes, base = [], [], [], [], 0
    for layer, labels in LAYER_LABELS.items():
        for a, (ax, lay) in enumerate(enc.axes.items()):
            rows = getattr(lay, layer)
            table = cache.table(ax, rows, layer) if cache else _table(rows, layer)
            s, e, lab = _spans(table, layer)
            starts.append(s)
            ends.append(e)
            cols.append(np.where(lab >= 0, base + a * len(labels) + lab, -1))
            if layer == "segments":
                extremes.append(table[2])
        base += n_axes * len(labels)
    col = np.concatenate(cols)
    mask = in_window(np.concatenate(starts), np.concatenate(ends), bounds[:, :1], bounds[:, 1:])
    ranges = np.zeros((len(names), n_axes))
    at = 0
    for a, ext in enumerate(extremes):  # the segments come first in the mask's columns
        if len(ext):
            ranges[:, a] = _ranges(ext, mask[:, at:at + len(ext)])
        at += len(ext)
    win, row = np.nonzero(mask & (col >= 0))
    flat = np.bincount(win * base + col[row], minlength=len(names) * base).reshape(len(names), -1)
    out = {}
    for k, (n, (w0, w1)) in enumerate(zip(names, bounds.tolist())):
        counts, at = {}, 0
        for layer, labels in LAYER_LABELS.items():
            size = n_axes * len(labels)
            counts[layer] = flat[k, at:at + size].reshape(n_axes, len(labels)).tolist()
            at += size
        out[n] = {"start": w0, "end": w1, "duration": w1 - w0, "range": ranges[k].tolist(),
                  "counts": counts}
    return out


def _ranges(extremes: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per window (rows of ``mask``): max - min of the segments' line values in it (0: none);
    ``extremes``: each segment's (max, min)."""
    hi, lo = extremes.T
    top = np.where(mask, hi, -np.inf).max(axis=1)
    bottom = np.where(mask, lo, np.inf).min(axis=1)
    return np.where(mask.any(axis=1), top - bottom, 0.0)


def summarise(enc: Encoding, cache: SpanCache | None = None) -> dict[str, Any]:
    """Label counts of every layer per axis, and the signal range per axis, for the whole
    encoding and for each state window: everything a :class:`FeatureSpec` needs, as plain
    JSON types (schema ``rcbht.summary/1``, the payload of ``rcbht/state_summary``)."""
    states = state_windows(enc)
    windows = _windows(enc, {"trial": (enc.t_start, enc.t_end), **states}, cache)
    return {"schema": "rcbht.summary/1", "axes": list(enc.axes),
            "last_state": list(states)[-1], "hlb": list(enc.hlb), "windows": windows}
