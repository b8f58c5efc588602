"""Primitive layer: growing-window regression segmenter, gradient labels and clean-up.

The segmenter follows the original (spec §2.1): windows grow by ``W`` samples while
R² > threshold; a failing window closes the segment before its last ``W`` samples, with the
slope of the failing fit; consecutive segments share their boundary sample. Samples arrive in
*chunks* of ``W`` (samples ``kW+1 .. kW+W``); every window is one anchor sample plus whole
chunks, so each step costs O(1) from per-chunk sums, online and offline alike.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from .ieee import div, outside

PRIM_LABELS = ("bpos", "mpos", "spos", "bneg", "mneg", "sneg", "cons", "pimp", "nimp", "none")
POSITIVE = frozenset(("bpos", "mpos", "spos"))
NEGATIVE = frozenset(("bneg", "mneg", "sneg"))
IMPULSE = frozenset(("pimp", "nimp"))


@dataclass(slots=True)
class Primitive:
    """One linear segment of an axis: line values, times, slope and gradient label."""

    avg: float
    max: float
    min: float
    t_start: float
    t_end: float
    gradient: float
    label: str = ""

    def copy(self) -> Primitive:
        return Primitive(self.avg, self.max, self.min, self.t_start, self.t_end,
                         self.gradient, self.label)

    def zero(self) -> None:
        self.avg = self.max = self.min = self.t_start = self.t_end = self.gradient = 0.0
        self.label = ""

    @property
    def is_zero(self) -> bool:
        return (self.label == "" and self.avg == 0.0 and self.max == 0.0 and self.min == 0.0
                and self.t_start == 0.0 and self.t_end == 0.0 and self.gradient == 0.0)

    @property
    def amplitude(self) -> float:
        return self.max - self.min

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


# --------------------------------------------------------------------------- chunk statistics

def chunk_stats(ts: Sequence, ys: Sequence, maximum, minimum) -> tuple:
    """Sums of one chunk of ``W`` samples, relative to the chunk's first time.

    ``ts``/``ys`` are ``W`` columns, each a float or an array (one entry per chunk and axis).
    The same expression order serves scalars and numpy arrays, so online (sample by sample)
    and offline (blocks) encodings are bit-identical.
    Returns ``(t_first, t_last, st, stt, sy, syy, sty, ymax, ymin, y_last)``.
    """
    t0 = ts[0]
    dts = [t - t0 for t in ts]
    st = dts[0]
    stt = dts[0] * dts[0]
    sy = ys[0]
    syy = ys[0] * ys[0]
    sty = dts[0] * ys[0]
    ymax = ys[0]
    ymin = ys[0]
    for dt, y in zip(dts[1:], ys[1:]):
        st = st + dt
        stt = stt + dt * dt
        sy = sy + y
        syy = syy + y * y
        sty = sty + dt * y
        ymax = maximum(ymax, y)
        ymin = minimum(ymin, y)
    return t0, ts[-1], st, stt, sy, syy, sty, ymax, ymin, ys[-1]


@dataclass(slots=True)
class Fit:
    """Least-squares line of a window (times relative to the window's anchor)."""

    slope: float
    r2: float
    ybar: float
    xbar: float

    def at(self, x: float) -> float:
        return self.ybar + self.slope * (x - self.xbar)


class AxisSegmenter:
    """Growing-window segmenter of one axis, fed one chunk of ``W`` samples at a time."""

    __slots__ = ("w", "thr", "cut", "segments", "ta", "ya", "n", "sx", "sxx", "sy", "syy",
                 "sxy", "wmax", "wmin", "first", "last_slope", "last_t", "last_y")

    def __init__(self, window: int, r2_threshold: float, ss_cutoff: float) -> None:
        self.w = window
        self.thr = r2_threshold
        self.cut = ss_cutoff
        self.segments: list[Primitive] = []
        self.n = 0
        self.first = True
        self.last_slope = math.nan
        self.ta = self.ya = self.last_t = self.last_y = 0.0
        self.sx = self.sxx = self.sy = self.syy = self.sxy = 0.0
        self.wmax = self.wmin = 0.0

    # -- window bookkeeping
    def start(self, t: float, y: float) -> None:
        """Take the trial's first sample as the anchor of the first window."""
        self._anchor(t, y)

    def _anchor(self, t: float, y: float) -> None:
        self.ta, self.ya = t, y
        self.n = 1
        self.sx = self.sxx = self.sxy = 0.0
        self.sy, self.syy = y, y * y
        self.wmax = self.wmin = y
        self.last_t, self.last_y = t, y

    def _add(self, c: tuple) -> None:
        tc, tl, st, stt, sy, syy, sty, ymax, ymin, yl = c
        k = self.w
        d = tc - self.ta
        self.sx += st + k * d
        self.sxx += stt + 2.0 * d * st + k * d * d
        self.sxy += sty + d * sy
        self.sy += sy
        self.syy += syy
        self.n += k
        if ymax > self.wmax:
            self.wmax = ymax
        if ymin < self.wmin:
            self.wmin = ymin
        self.last_t, self.last_y = tl, yl

    def _fit(self, n: float, sx: float, sxx: float, sy: float, syy: float, sxy: float) -> Fit:
        sxx_c = sxx - sx * sx / n
        sxy_c = sxy - sx * sy / n
        sstot = syy - sy * sy / n
        slope = div(sxy_c, sxx_c)
        ssres = sstot - slope * sxy_c
        if ssres < self.cut:
            ssres = 0.0
        if sstot < self.cut:
            sstot = 0.0
        r2 = 1.0 - div(ssres, sstot)
        if r2 != r2 or math.isinf(r2):
            r2 = 1.0
        return Fit(slope, r2, sy / n, sx / n)

    def _window_fit(self) -> Fit:
        return self._fit(self.n, self.sx, self.sxx, self.sy, self.syy, self.sxy)

    def _close(self, fit: Fit, t_end: float) -> None:
        a, b = fit.at(0.0), fit.at(t_end - self.ta)
        hi, lo = (a, b) if a >= b else (b, a)
        t0 = self.ta
        if t_end == t0:
            t_end += t_end / 20
        self.segments.append(Primitive((hi + lo) / 2, hi, lo, t0, t_end, fit.slope))

    # -- one step of the original loop
    def push_chunk(self, c: tuple) -> None:
        """Add a full chunk and test the grown window (one iteration of the original loop)."""
        prev_t, prev_y = self.last_t, self.last_y
        self._add(c)
        fit = self._window_fit()
        self.last_slope = fit.slope
        if fit.r2 > self.thr:
            self.first = False
            return
        if self.first:  # the very first window closes as a whole (samples 0..W)
            self.first = False
            self._close(fit, self.last_t)
            self._anchor(self.last_t, self.last_y)
            return
        self._close(fit, prev_t)
        self._anchor(prev_t, prev_y)
        self._add(c)

    def final_segment(self, tail_t: Sequence[float], tail_y: Sequence[float]) -> Primitive | None:
        """The segment still open at the end of the data (raw max/min), without mutating."""
        if self.n == 0:
            return None
        n, sx, sxx, sy, syy, sxy = self.n, self.sx, self.sxx, self.sy, self.syy, self.sxy
        hi, lo, t_end = self.wmax, self.wmin, self.last_t
        slope = self._window_fit().slope if n > 1 else math.nan
        if len(tail_t):
            c = chunk_stats(tail_t, tail_y, max, min)
            tc, tl, st, stt, csy, csyy, sty, ymax, ymin, _ = c
            k = len(tail_t)
            d = tc - self.ta
            sx += st + k * d
            sxx += stt + 2.0 * d * st + k * d * d
            sxy += sty + d * csy
            sy += csy
            syy += csyy
            n += k
            hi, lo, t_end = max(hi, ymax), min(lo, ymin), tl
            slope = self._fit(n, sx, sxx, sy, syy, sxy).slope
        if n < 2:
            return None
        t0 = self.ta
        if t_end == t0:
            t_end += t_end / 20
        return Primitive((hi + lo) / 2, hi, lo, t0, t_end, slope)


# --------------------------------------------------------------------------------- labels

def gradient_label(g: float, thresholds: Sequence[float], tol: float = 1e-9) -> str:
    """Label a slope with the 9 gradient labels; ties within ``tol`` count as exact.

    The original crashes on a slope of exactly ``-pimp``; here it is ``nimp`` (mirror of
    ``pimp``). NaN is rejected.
    """
    if g != g:
        raise ValueError("gradient is NaN: the signal contains NaN/inf samples")
    p, b, m, s = thresholds
    mag = abs(g)
    for thr in thresholds:
        if abs(mag - thr) <= tol * thr:
            mag = thr
            break
    if g >= 0:
        if mag >= p:
            return "pimp"
        if mag >= b:
            return "bpos"
        if mag >= m:
            return "mpos"
        if mag >= s:
            return "spos"
        return "cons"
    if mag >= p:
        return "nimp"
    if mag >= b:
        return "bneg"
    if mag >= m:
        return "mneg"
    if mag >= s:
        return "sneg"
    return "cons"


# ------------------------------------------------------------------------------- clean-up

def _merge_run(run: list[Primitive]) -> Primitive:
    """Merge a run of equal labels (divisor k for k >= 2 rows absorbed: the original's bug)."""
    k = len(run) - 1
    first = run[0]
    if k == 1:
        avg = (run[0].avg + run[1].avg) / 2
        grad = (run[0].gradient + run[1].gradient) / 2
    else:
        avg = sum(p.avg for p in run) / k
        grad = sum(p.gradient for p in run) / k
    return Primitive(avg, max(p.max for p in run), min(p.min for p in run), first.t_start,
                     run[-1].t_end, grad, first.label)


def merge_label_runs(prims: list[Primitive]) -> list[Primitive]:
    """Merge adjacent primitives with equal labels until none remain (spec §2.3.1)."""
    out: list[Primitive] = []
    i, n = 0, len(prims)
    while i < n:
        j = i + 1
        while j < n and prims[j].label == prims[i].label:
            j += 1
        out.append(prims[i].copy() if j == i + 1 else _merge_run(prims[i:j]))
        i = j
    return out


def _absorb(a: Primitive, b: Primitive, label: str) -> None:
    a.avg = (a.avg + b.avg) / 2
    a.gradient = (a.gradient + b.gradient) / 2
    a.max = max(a.max, b.max)
    a.min = min(a.min, b.min)
    a.t_end = b.t_end
    a.label = label
    b.zero()


def duration_pass(prims: list[Primitive], amp_window: Sequence[float],
                  dur_window: Sequence[float]) -> list[Primitive]:
    """Absorb a much shorter neighbour of similar amplitude (spec §2.3.2), drop zero rows."""
    lo_a, hi_a = amp_window
    lo_d, hi_d = dur_window
    for i in range(len(prims) - 1):
        p, q = prims[i], prims[i + 1]
        if p.label in IMPULSE:
            continue
        if outside(div(abs(q.max - q.min), abs(p.max - p.min)), lo_a, hi_a):
            continue
        ratio = div(p.t_end - p.t_start, q.t_end - q.t_start)
        if ratio == 0.0 or math.isinf(ratio):
            continue
        if ratio > hi_d:
            _absorb(p, q, p.label)
        elif ratio < lo_d:
            _absorb(p, q, q.label)
    return [p for p in prims if not p.is_zero]


def clean_primitives(raw: list[Primitive], amp_window: Sequence[float],
                     dur_window: Sequence[float]) -> list[Primitive]:
    """The primitive clean-up: label-run merging, one duration pass, zero rows removed."""
    return duration_pass(merge_label_runs(raw), amp_window, dur_window)
