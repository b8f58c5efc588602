"""Low-level behaviour (LLB) layer: MC pairing and the refinement cycles (spec §4)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .composites import CONTACT, MC_LABELS, MotionComposite
from .ieee import div, sim

LLB_LABELS = ("FX", "CT", "PS", "PL", "AL", "SH", "U", "N")
MC_CODE = {label: i + 1 for i, label in enumerate(MC_LABELS)}  # a=1 .. z=10
LLB_CODE = {label: i + 1 for i, label in enumerate(LLB_LABELS)}  # FX=1 .. N=8
SINGLE, NOISE_SINGLE = 10, 9  # mc2 codes of a single LLB ("z") and of an unknown MC ("n")


def mc_code_name(code: int) -> str:
    """Print an mc1/mc2 code through the MC alphabet, as the original (0 and 10 are 'z')."""
    return MC_LABELS[code - 1] if 1 <= code <= 9 else "z"


@dataclass(slots=True)
class Behavior:
    """A low-level behaviour: one or two MCs with per-MC and combined values."""

    label: str
    avg1: float
    avg2: float
    avg: float
    max1: float
    max2: float
    max: float
    amp1: float
    amp2: float
    amp: float
    mc1: int
    mc2: int
    t1_start: float
    t1_end: float
    t2_start: float
    t2_end: float
    t_avg: float

    def zero(self) -> None:
        self.label = ""
        self.avg1 = self.avg2 = self.avg = self.max1 = self.max2 = self.max = 0.0
        self.amp1 = self.amp2 = self.amp = 0.0
        self.mc1 = self.mc2 = 0
        self.t1_start = self.t1_end = self.t2_start = self.t2_end = self.t_avg = 0.0

    @property
    def span(self) -> tuple[float, float]:
        times = (self.t1_start, self.t1_end, self.t2_start, self.t2_end)
        return min(times), max(times)


def _pair(label: str, a: MotionComposite, b: MotionComposite) -> Behavior:
    return Behavior(label, a.avg, b.avg, (a.avg + b.avg) / 2, a.max, b.max, max(a.max, b.max),
                    a.amp, b.amp, max(a.amp, b.amp), MC_CODE[a.label], MC_CODE[b.label],
                    a.t1_start, a.t2_end, b.t1_start, b.t2_end, (a.t_avg + b.t_avg) / 2)


def _single(label: str, m: MotionComposite, mc2: int = SINGLE) -> Behavior:
    return Behavior(label, m.avg, m.avg, m.avg, m.max, m.max, m.max, m.amp, m.amp, m.amp,
                    MC_CODE.get(m.label, NOISE_SINGLE), mc2, m.t1_start, m.t1_end, m.t2_start,
                    m.t2_end, (m.t1_start + m.t2_end) / 2)


_SAME_PAIR = {"k": "FX", "i": "PS", "d": "PL"}


def pair_composites(mcs: list[MotionComposite], cfg: Mapping[str, Any]) -> list[Behavior]:
    """Walk the cleaned MCs and pair them into LLBs (the sticky "long" flag of the original)."""
    long_dur = cfg["long_duration"]
    out: list[Behavior] = []
    long = False
    idx, n = 0, len(mcs)
    while idx < n:
        m = mcs[idx]
        nxt = mcs[idx + 1] if idx + 1 < n else m
        lab = m.label
        if lab in ("k", "i", "d", "a") and m.duration >= long_dur:
            long = True
        step = 1
        if lab in _SAME_PAIR:
            if nxt.label == lab:
                out.append(_pair(_SAME_PAIR[lab], m, nxt))
                step = 2
            else:
                out.append(_single(_SAME_PAIR[lab] if long else "N", m))
        elif lab in CONTACT:
            if nxt.label == "c" or {lab, nxt.label} == {"pc", "nc"}:
                out.append(_pair("CT", m, nxt))
                step = 2
            else:
                out.append(_single("CT", m))
        elif lab == "a":
            reach = 1 if m.duration > long_dur else 2
            window = range(idx + 1, min(idx + reach, n - 1) + 1) if idx + 1 < n else [idx]
            partner = next((j for j in window if mcs[j].label == "a"), None)
            if partner is None:
                out.append(_single("AL" if long else "N", m))
            else:
                p = mcs[partner]
                out.append(_pair("AL" if p.amp < m.amp else "SH", m, p))
                step = partner - idx + 1 if partner != idx else 1
        else:
            out.append(_single("N", m, NOISE_SINGLE))
        if nxt is m and step == 2:
            step = 1
        idx += step
    return out


# ----------------------------------------------------------------------------- refinement

def _merge(rows: list[Behavior], i: int, label: str | None = None) -> None:
    """Merge row ``i+1`` into row ``i`` with the original's field updates and fix-ups."""
    a, m = rows[i], rows[i + 1]
    if label is not None:
        a.label = label
    a.avg2 = m.avg2
    a.avg = (a.avg + m.avg) / 2
    a.max1 = max(a.max1, a.max2)
    a.max = max(a.max, m.max)
    a.amp2 = m.amp2
    a.amp = max(a.amp, m.amp)
    a.mc1 = a.mc2 = LLB_CODE[a.label]
    a.t1_end = a.t2_end
    a.t2_start = m.t1_start
    a.t2_end = m.t2_end
    if m.t2_end == a.t1_start:
        a.t1_start = m.t1_start
    if a.t1_end > a.t2_end:
        a.t2_end = a.t1_end
    if a.t2_start < a.t1_start:
        a.t1_start = a.t2_start
    if a.t2_end < m.t1_start:
        a.t1_start = a.t2_start
    a.t_avg = (a.t1_start + a.t2_end) / 2
    m.zero()


def _drop_zero(rows: list[Behavior]) -> list[Behavior]:
    return [b for b in rows if b.label]


def _duration_context(rows: list[Behavior], cfg: Mapping[str, Any]) -> list[Behavior]:
    """Pass 1: merge a much shorter neighbour; stops at the first eligible pair that does not.

    The original loops forever on an amplitude ratio of 0 or inf; here that pair is skipped.
    """
    amp_limit, ratio = cfg["duration_amp_ratio"], cfg["duration_ratio"]
    i, r = 0, len(rows)
    while i < r - 2:
        a, b = rows[i], rows[i + 1]
        if "CT" in (a.label, b.label) or a.mc2 in (8, 10) or b.mc2 in (8, 10):
            i += 1
            continue
        ra = div(abs(b.amp), abs(a.amp))
        if ra == 0.0 or math.isinf(ra):
            i += 1
            continue
        if ra > amp_limit:
            break
        da = (a.t1_end if a.mc2 == 6 else a.t2_end) - a.t1_start
        db = (b.t1_end if b.mc2 == 6 and a.mc2 != 6 else b.t2_end) - b.t1_start
        q = div(da, db)
        if q > ratio:
            _merge(rows, i)
        elif q < 1 / ratio:
            rows[i], rows[i + 1] = b, a
            _merge(rows, i)
        else:
            break
        i += 3
    return _drop_zero(rows)


def _pairwise(rows: list[Behavior], firsts: frozenset, seconds: frozenset, label: str,
              test) -> list[Behavior]:
    for i in range(len(rows) - 1):
        a, b = rows[i], rows[i + 1]
        if a.label in firsts and b.label in seconds and test(a, b):
            _merge(rows, i, label)
    return _drop_zero(rows)


def _merge_equal(rows: list[Behavior]) -> list[Behavior]:
    while True:
        merged = False
        for i in range(len(rows) - 1):
            if rows[i].label and rows[i].label == rows[i + 1].label:
                _merge(rows, i)
                merged = True
        rows = _drop_zero(rows)
        if not merged:
            return rows


_PS_PL = frozenset(("PS", "PL"))
_AL_SH = frozenset(("AL", "SH"))
_MOVES = frozenset(("PS", "PL", "AL", "SH"))
_FX = frozenset(("FX",))


def refine_once(rows: list[Behavior], cfg: Mapping[str, Any]) -> list[Behavior]:
    """One call of the original ``Refinement`` (6 passes)."""
    rows = _duration_context(rows, cfg)
    f1, _ = cfg["push_pull_merge"]
    rows = _pairwise(rows, _PS_PL, _PS_PL, "AL",
                     lambda a, b: a.label != b.label and sim(a.amp, b.amp, f1))
    rows = _pairwise(rows, _AL_SH, _AL_SH, "AL", lambda a, b: b.amp < a.amp)
    rows = _merge_equal(rows)
    fa, fv = cfg["align_push_merge"]
    rows = _pairwise(rows, _AL_SH, _PS_PL, "AL",
                     lambda a, b: sim(a.amp, b.amp, fa) and sim(a.avg, b.avg, fv))
    fa, fv = cfg["fixed_merge"]
    fixed = lambda a, b: sim(a.amp, b.amp, fa) and sim(a.avg, b.avg, fv)  # noqa: E731
    rows = _pairwise_either(rows, fixed)
    return rows


def _pairwise_either(rows: list[Behavior], test) -> list[Behavior]:
    """Pass 6: {PS, PL, AL, SH} next to FX (either order) merge into FX."""
    for i in range(len(rows) - 1):
        a, b = rows[i], rows[i + 1]
        pair = (a.label in _MOVES and b.label == "FX") or (a.label == "FX" and b.label in _MOVES)
        if pair and test(a, b):
            _merge(rows, i, "FX")
    return _drop_zero(rows)


def behaviors(mcs: list[MotionComposite], cfg: Mapping[str, Any]) -> list[Behavior]:
    """Pair the cleaned MCs into LLBs and refine them ``refinement_cycles`` times. Every
    change a refinement makes is a merge, which drops a row: a cycle that keeps them all
    changed nothing, and neither would the later ones, so the cycles stop there."""
    rows = pair_composites(mcs, cfg)
    for _ in range(int(cfg["refinement_cycles"])):
        n = len(rows)
        rows = refine_once(rows, cfg)
        if len(rows) == n:
            break
    return rows
