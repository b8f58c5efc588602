"""Motion-composite (MC) layer: pairing of cleaned primitives and the clean-up cycles (spec §3)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .ieee import div, outside, sim
from .primitives import NEGATIVE, POSITIVE, Primitive

MC_LABELS = ("a", "i", "d", "k", "pc", "nc", "c", "u", "n", "z")
CONTACT = frozenset(("pc", "nc", "c"))


@dataclass(slots=True)
class MotionComposite:
    """A pair (or single) of primitives with its label, values and the two primitives' times."""

    label: str
    avg: float
    max: float
    amp: float
    label1: str
    label2: str
    t1_start: float
    t1_end: float
    t2_start: float
    t2_end: float
    t_avg: float

    def copy(self) -> MotionComposite:
        return MotionComposite(self.label, self.avg, self.max, self.amp, self.label1,
                               self.label2, self.t1_start, self.t1_end, self.t2_start,
                               self.t2_end, self.t_avg)

    def zero(self) -> None:
        self.label = self.label1 = self.label2 = ""
        self.avg = self.max = self.amp = 0.0
        self.t1_start = self.t1_end = self.t2_start = self.t2_end = self.t_avg = 0.0

    @property
    def is_zero(self) -> bool:
        """A row deleted by a merge (live rows always carry a label)."""
        return not self.label

    @property
    def duration(self) -> float:
        return self.t2_end - self.t1_start


def _kind(label: str) -> str:
    if label in POSITIVE:
        return "P"
    if label in NEGATIVE:
        return "N"
    if label == "cons":
        return "K"
    if label == "pimp":
        return "I+"
    if label == "nimp":
        return "I-"
    raise ValueError(f"primitive without a gradient label: {label!r}")


# (first, second) -> (label if the ratio test passes / no test, label if it fails, test?)
_PAIRING: dict[tuple[str, str], tuple[str, str, bool]] = {
    ("P", "P"): ("i", "i", True), ("P", "N"): ("a", "i", True), ("P", "K"): ("i", "i", True),
    ("N", "P"): ("a", "d", True), ("N", "N"): ("d", "d", True), ("N", "K"): ("d", "d", True),
    ("K", "P"): ("i", "k", True), ("K", "N"): ("d", "k", True), ("K", "K"): ("k", "k", True),
}
for _first in ("P", "N", "K"):
    _PAIRING[(_first, "I+")] = ("pc", "pc", False)
    _PAIRING[(_first, "I-")] = ("nc", "nc", False)
_PAIRING.update({
    ("I+", "P"): ("pc", "", False), ("I+", "N"): ("c", "", False), ("I+", "K"): ("pc", "", False),
    ("I+", "I+"): ("pc", "", False), ("I+", "I-"): ("c", "", False),
    ("I-", "P"): ("c", "", False), ("I-", "N"): ("nc", "", False), ("I-", "K"): ("nc", "", False),
    ("I-", "I+"): ("c", "", False), ("I-", "I-"): ("nc", "", False),
})

# pairs whose amplitude is |max(p2) - min(p1)| ("type A"); all others use the overall range
_TYPE_A = frozenset([("P", "P"), ("P", "K"), ("P", "I+"), ("P", "I-"), ("N", "P"), ("K", "P"),
                     ("I+", "P"), ("I+", "I+"), ("I+", "K"), ("I-", "P"), ("I-", "I+")])

# grad labels stored for a K or impulse first primitive, by partner kind
_STORED = {
    "K": {"P": "mpos", "N": "mneg", "K": "cons", "I+": "pimp", "I-": "nimp"},
    "I+": {"P": "mpos", "I+": "mpos", "N": "mneg", "K": "cons", "I-": "nimp"},
    "I-": {"P": "mpos", "N": "mneg", "K": "cons", "I+": "pimp", "I-": "nimp"},
}


def _ratio_test_passes(p1: Primitive, p2: Primitive, cfg: Mapping[str, Any]) -> bool:
    d1, d2 = p1.duration, p2.duration
    if d1 == 0 or d2 == 0 or math.isinf(d1) or math.isinf(d2):
        raise ValueError(f"primitive of zero or infinite duration at t={p1.t_start:.5f}s "
                         "(the original aborts here)")
    lo_a, hi_a = cfg["pair_amp_ratio"]
    lo_d, hi_d = cfg["pair_dur_ratio"]
    amp_ratio = div(p2.amplitude, p1.amplitude)
    dur_ratio = d2 / d1
    return not (outside(amp_ratio, lo_a, hi_a) or dur_ratio > hi_d or dur_ratio < lo_d)


def _amplitude(k1: str, k2: str, p1: Primitive, p2: Primitive) -> float:
    if (k1, k2) in _TYPE_A:
        return abs(p2.max - p1.min)
    return max(p1.max, p2.max) - min(p1.min, p2.min)


def pair_primitives(prims: list[Primitive], cfg: Mapping[str, Any]) -> list[MotionComposite]:
    """Walk the cleaned primitives and pair each with the next (the last with itself)."""
    return walk_pairs(prims, cfg)[0]


def walk_pairs(prims: list[Primitive], cfg: Mapping[str, Any], start: int = 0,
               stop: int | None = None) -> tuple[list[MotionComposite], int]:
    """The pairing walk over the cleaned primitives.

    Args:
        prims: the cleaned primitives.
        cfg: the profile's motion-composite settings.
        start: the primitive the walk starts at.
        stop: take only the steps that read no primitive at or after this one (so they stay
            the same whatever follows ``prims[:stop]``); None: walk to the end.

    Returns:
        The walk's MCs and the primitive where it stopped.
    """
    out: list[MotionComposite] = []
    idx, n = start, len(prims)
    while idx < n and (stop is None or idx + 1 < stop):
        p1 = prims[idx]
        p2 = prims[idx + 1] if idx + 1 < n else p1
        k1, k2 = _kind(p1.label), _kind(p2.label)
        label, fail_label, test = _PAIRING[(k1, k2)]
        pair = True
        if test and not _ratio_test_passes(p1, p2, cfg):
            label, pair = fail_label, False
        amp = _amplitude(k1, k2, p1, p2)
        if not pair:
            lbl = "cons" if k1 == "K" else p1.label
            mid = (p1.t_start + p1.t_end) / 2
            out.append(MotionComposite(label, p1.avg, p1.max, amp, lbl, lbl, p1.t_start,
                                       p1.t_start, p1.t_end, p1.t_end, mid))
            idx += 1
            continue
        if k1 in ("P", "N"):
            l1, l2 = p1.label, p2.label
        else:
            l1, l2 = ("cons" if k1 == "K" else p1.label), _STORED[k1][k2]
        out.append(MotionComposite(label, (p1.avg + p2.avg) / 2, max(p1.max, p2.max), amp, l1,
                                   l2, p1.t_start, p1.t_end, p2.t_start, p2.t_end,
                                   (p1.t_start + p2.t_end) / 2))
        idx += 2 if p2 is not p1 else 1
    return out, idx


# ------------------------------------------------------------------------------- clean-up

def _drop_zero(mcs: list[MotionComposite]) -> list[MotionComposite]:
    return [m for m in mcs if m.label]


def _merge(a: MotionComposite, b: MotionComposite, into: MotionComposite, t1_end: float) -> None:
    """Merge the neighbours ``a``, ``b`` into ``into`` (one of them; the other is zeroed): mean
    avg, max max, ``into``'s amplitude; it spans ``a``'s start to ``b``'s end, its second
    primitive starting at ``b``'s start."""
    avg, mx = (a.avg + b.avg) / 2, max(a.max, b.max)
    t1_start, t2_start, t2_end = a.t1_start, b.t1_start, b.t2_end
    label1, label2 = a.label1, b.label2
    into.avg, into.max, into.label1, into.label2 = avg, mx, label1, label2
    into.t1_start, into.t1_end, into.t2_start, into.t2_end = t1_start, t1_end, t2_start, t2_end
    into.t_avg = (t1_start + t2_end) / 2
    (b if into is a else a).zero()


def _merge_into_first(a: MotionComposite, b: MotionComposite, label: str | None = None) -> None:
    """Merge ``b`` into ``a`` (the k = 1 repeat rule); ``a``'s first primitive ends where
    ``b`` ends, as the original's."""
    _merge(a, b, a, b.t2_end)
    if label is not None:
        a.label = label


def _adjustment_runs(mcs: list[MotionComposite], start: int, cfg: Mapping[str, Any]) -> None:
    """Step 1 [S]: merge runs of similar 'a' composites (with the original's look-ahead)."""
    f = cfg["adjust_similarity"]
    step, offset = cfg["step"], cfg["step_offset"]
    r = len(mcs)
    count, pending = 0, False
    for i in range(start, r - 1):
        m, nxt = mcs[i], mcs[i + 1]
        if m.is_zero or m.label != "a" or nxt.label != "a":
            continue
        if sim(m.avg, nxt.avg, f):
            count += 1
            pending = True
        if not (pending and count > 0 and i + 3 < r):
            continue
        if mcs[i + 2].label == "a" and sim(mcs[i + 2].avg, mcs[i + 3].avg, f):
            continue
        first, last = i - (count - 1), i + 1
        block = mcs[first:last + 1]
        head = mcs[first]
        head.label = "a"
        head.avg = sum(b.avg for b in block) / len(block)
        head.max = sum(b.max for b in block) / len(block)
        head.amp = max(b.amp for b in block)
        t2e = mcs[last].t2_end
        head.t1_end = (t2e + head.t1_start) / 2 - step
        head.t2_start = head.t1_end + offset
        head.t2_end = t2e
        head.t_avg = (head.t1_start + head.t2_end) / 2
        for b in mcs[first + 1:last + 1]:
            b.zero()
        count, pending = 0, False


def _merge_repeats(mcs: list[MotionComposite]) -> list[MotionComposite]:
    """Step 2: merge runs of equal non-'a' labels into their first row, until stable."""
    while True:
        changed = False
        i, r = 0, len(mcs)
        while i < r:
            j = i + 1
            while j < r and mcs[j].label == mcs[i].label and mcs[i].label != "a":
                j += 1
            if j > i + 1:
                head, run = mcs[i], mcs[i:j]
                head.avg = sum(m.avg for m in run) / len(run)
                head.max = max(m.max for m in run)
                if len(run) == 2:
                    head.label2 = run[1].label2
                head.t2_end = run[-1].t2_end
                head.t2_start = run[-1].t1_start
                head.t1_end = head.t2_end
                head.t_avg = (head.t1_start + head.t2_end) / 2
                for m in run[1:]:
                    m.zero()
                changed = True
            i = j
        mcs = _drop_zero(mcs)
        if not changed:
            return mcs


_RELABEL = {"cons": "k", "pimp": "pc", "nimp": "nc"}


def _relabel_from(grad_label: str) -> str:
    if grad_label in POSITIVE:
        return "i"
    if grad_label in NEGATIVE:
        return "d"
    return _RELABEL.get(grad_label, grad_label)


def _amp_skip(a: MotionComposite, b: MotionComposite, lo: float, hi: float) -> bool:
    """True when the amplitude ratio |b|/|a| is 0, inf or outside [lo, hi] (NaN: False)."""
    den, num = abs(a.amp), abs(b.amp)
    if den == 0.0:
        return num != 0.0
    q = num / den
    return q == 0.0 or q > hi or q < lo or math.isinf(q)


def _duration_relabel(mcs: list[MotionComposite], start: int, cfg: Mapping[str, Any]
                      ) -> tuple[float, int]:
    """Step 3 [S]: relabel an MC whose one primitive dominates its duration; returns maxAmp
    and how many labels changed."""
    ratio = cfg["duration_ratio"]
    lo, hi = cfg["duration_amp_ratio"]
    max_amp, changed = 0.0, 0
    for i in range(start, len(mcs) - 1):
        m = mcs[i]
        if m.label in CONTACT or _amp_skip(m, mcs[i + 1], lo, hi):
            continue
        p1, p2 = m.t1_end - m.t1_start, m.t2_end - m.t2_start
        if p1 == 0 or p2 == 0:
            continue
        q = p1 / p2
        label = m.label
        if q > ratio:
            label = _relabel_from(m.label1)
        elif q < 1 / ratio:
            label = _relabel_from(m.label2)
        changed += label != m.label
        m.label = label
        max_amp = max(max_amp, m.amp)
    return max_amp, changed


def _duration_merge(mcs: list[MotionComposite], start: int, cfg: Mapping[str, Any]) -> None:
    """Step 4 [S]: absorb a much shorter neighbouring MC."""
    ratio = cfg["duration_ratio"]
    lo, hi = cfg["duration_amp_ratio"]
    for i in range(start, len(mcs) - 1):
        m, nxt = mcs[i], mcs[i + 1]
        if m.label in CONTACT or _amp_skip(m, nxt, lo, hi):
            continue
        c1, c2 = m.t2_end - m.t1_start, nxt.t2_end - nxt.t1_start
        if c1 == 0 or c2 == 0:
            continue
        q = c1 / c2
        if q > ratio:
            _merge_into_first(m, nxt)
        elif q < 1 / ratio:
            _merge(m, nxt, nxt, m.t2_end)  # the duration rule's other side


def _pair_merge(mcs: list[MotionComposite], start: int, pairs: frozenset, label: str,
                f_amp: float, f_avg: float) -> None:
    """Steps 6/7 [S]: merge similar neighbouring pairs of the given label pairs."""
    for i in range(start, len(mcs) - 1):
        m, nxt = mcs[i], mcs[i + 1]
        if (m.label, nxt.label) not in pairs:
            continue
        if sim(m.amp, nxt.amp, f_amp) and sim(m.avg, nxt.avg, f_avg):
            m.amp = max(m.amp, nxt.amp)
            _merge_into_first(m, nxt, label)


_ADJUST_PAIRS = frozenset([("a", "i"), ("a", "d"), ("i", "a"), ("d", "a")])
_CONST_PAIRS = frozenset([("i", "k"), ("k", "i"), ("d", "k"), ("k", "d"), ("d", "i"), ("i", "d")])


def _start_index(mcs: list[MotionComposite], rotation_start: float | None) -> int:
    if rotation_start is None:
        return len(mcs)
    for i, m in enumerate(mcs):
        if m.t2_end > rotation_start:
            return i
    return len(mcs)


def cleanup_once(mcs: list[MotionComposite], rotation_start: float | None,
                 cfg: Mapping[str, Any]) -> list[MotionComposite]:
    """One call of the original ``cleanUp`` (7 steps; [S] steps start at the Rotation start)."""
    return _cleanup_once(mcs, rotation_start, cfg)[0]


def _cleanup_once(mcs: list[MotionComposite], rotation_start: float | None,
                  cfg: Mapping[str, Any]) -> tuple[list[MotionComposite], bool]:
    """:func:`cleanup_once`, and whether it changed anything. Every merge zeroes a row that
    is then dropped, so the rows come out fewer; the other changes are the relabelling of
    step 3 and the contact demotion, which are counted."""
    n_in = len(mcs)
    start = _start_index(mcs, rotation_start)
    _adjustment_runs(mcs, start, cfg)
    mcs = _drop_zero(mcs)
    mcs = _merge_repeats(mcs)
    max_amp, relabelled = _duration_relabel(mcs, start, cfg)
    _duration_merge(mcs, start, cfg)
    mcs = _drop_zero(mcs)
    demote = cfg["contact_demotion"]
    demoted = 0
    for m in mcs:
        if m.label in ("pc", "nc") and abs(m.amp) < demote * abs(max_amp):
            m.label = "i" if m.label == "pc" else "d"
            demoted += 1
    _pair_merge(mcs, start, _ADJUST_PAIRS, "a", *cfg["adjust_merge"])
    mcs = _drop_zero(mcs)
    _pair_merge(mcs, start, _CONST_PAIRS, "k", *cfg["constant_merge"])
    mcs = _drop_zero(mcs)
    return mcs, bool(relabelled or demoted or len(mcs) != n_in)


def compose(prims: list[Primitive], rotation_start: float | None,
            cfg: Mapping[str, Any]) -> list[MotionComposite]:
    """Pair the cleaned primitives and run the clean-up ``cleanup_cycles`` times."""
    return clean_composites(pair_primitives(prims, cfg), rotation_start, cfg)


def clean_composites(mcs: list[MotionComposite], rotation_start: float | None,
                     cfg: Mapping[str, Any]) -> list[MotionComposite]:
    """The ``cleanup_cycles`` clean-up calls on the paired MCs (which they modify). A call
    that changes nothing returns its input as it was, and so would every later call: the
    cycles stop there."""
    for _ in range(int(cfg["cleanup_cycles"])):
        mcs, changed = _cleanup_once(mcs, rotation_start, cfg)
        if not changed:
            break
    return mcs
