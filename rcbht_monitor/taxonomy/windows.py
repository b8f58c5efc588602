"""Label counts of a layer's rows per time window: what the feature vectors read.

The rows of one axis and layer are counted in every window at once, with the membership
rule of :mod:`rcbht_monitor.features.counts` (an element counts where its time span overlaps the
window; one of zero length where it lies). Compiled by mypyc with the rule layers (so the
accumulators are locals: a float kept in a list would be boxed at every update).
"""

from __future__ import annotations

import math

from .behaviors import Behavior
from .composites import MotionComposite
from .primitives import Primitive


def inside(s: float, e: float, w0: float, w1: float) -> bool:
    """Whether the span ``[s, e]`` counts in the window ``[w0, w1]`` (NaN: never)."""
    if e <= s:
        return w0 <= s <= w1
    return s < w1 and e > w0


def _add(label: str, s: float, e: float, columns: dict[str, int], w0: list[float],
         w1: list[float], out: list[list[int]]) -> None:
    """Count a row of ``label`` spanning ``s``..``e`` in every window it counts in."""
    col = columns.get(label, -1)
    if col < 0:
        return
    for k in range(len(w0)):
        if inside(s, e, w0[k], w1[k]):
            out[k][col] += 1


def count_primitives(rows: list[Primitive], columns: dict[str, int], w0: list[float],
                     w1: list[float], out: list[list[int]]) -> None:
    """Add each row to the counts of every window it counts in.

    Args:
        rows: the segments or primitives.
        columns: each counted label's column (labels not in it are not counted).
        w0, w1: the windows' start and end times: window ``k`` is ``[w0[k], w1[k]]``.
        out: the counts, ``out[k][column]`` of window ``k`` (added to).
    """
    for p in rows:
        _add(p.label, p.t_start, p.t_end, columns, w0, w1, out)


def count_composites(rows: list[MotionComposite], columns: dict[str, int], w0: list[float],
                     w1: list[float], out: list[list[int]]) -> None:
    """:func:`count_primitives` for MCs (span: first start to second end)."""
    for m in rows:
        _add(m.label, m.t1_start, m.t2_end, columns, w0, w1, out)


def count_behaviors(rows: list[Behavior], columns: dict[str, int], w0: list[float],
                    w1: list[float], out: list[list[int]]) -> None:
    """:func:`count_primitives` for LLBs (span: the extremes of their four times; one of
    them NaN: counted nowhere)."""
    for b in rows:
        times = [b.t1_start, b.t1_end, b.t2_start, b.t2_end]
        if not any(math.isnan(t) for t in times):
            _add(b.label, min(times), max(times), columns, w0, w1, out)


def segment_ranges(rows: list[Primitive], w0: list[float], w1: list[float]) -> list[float]:
    """Per window: max - min of the line values of the segments that count in it (0.0 for
    none; NaN when one of them has a NaN value)."""
    out = []
    for k in range(len(w0)):
        a, b = w0[k], w1[k]
        top, bottom, seen, nan = -math.inf, math.inf, False, False
        for p in rows:
            if not inside(p.t_start, p.t_end, a, b):
                continue
            seen = True
            if math.isnan(p.max) or math.isnan(p.min):
                nan = True
            top, bottom = max(top, p.max), min(bottom, p.min)
        out.append(math.nan if nan else (top - bottom if seen else 0.0))
    return out
