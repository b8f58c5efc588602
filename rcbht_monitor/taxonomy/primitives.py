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
    def amplitude(self) -> float:
        return self.max - self.min

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


# --------------------------------------------------------------------------- chunk statistics

def chunk_stats(ts: Sequence, ys: Sequence, maximum, minimum) -> tuple:
    """Sums of one chunk of ``W`` samples, relative to the chunk's first time.

    The same expression order serves scalars and numpy arrays, so online (sample by sample)
    and offline (blocks) encodings are bit-identical.

    Args:
        ts, ys: ``W`` columns of times and values, each a float or an array (one entry per
            chunk and axis).
        maximum, minimum: the max and min of two such columns (``max``/``min`` for floats,
            ``numpy.maximum``/``numpy.minimum`` for arrays).

    Returns:
        ``(t_first, t_last, st, stt, sy, syy, sty, ymax, ymin, y_last)``.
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

    __slots__ = ("w", "thr", "cut", "floor2", "segments", "ta", "n", "sx", "sxx", "sy",
                 "syy", "sxy", "wmax", "wmin", "first", "last_t", "last_y", "origin")

    def __init__(self, window: int, r2_threshold: float, ss_cutoff: float,
                 noise_floor: float = 0.0) -> None:
        """A window's sums of squares below ``max(ss_cutoff, n * noise_floor**2)`` (``n``
        its samples) count as 0: a line that fits to within the noise floor's RMS is a
        perfect fit (0: the original's fixed cut-off)."""
        self.w = window
        self.thr = r2_threshold
        self.cut = ss_cutoff
        self.floor2 = noise_floor * noise_floor
        self.segments: list[Primitive] = []
        self.n = 0
        self.first = True
        self.ta = self.last_t = self.last_y = self.origin = 0.0
        self.sx = self.sxx = self.sy = self.syy = self.sxy = 0.0
        self.wmax = self.wmin = 0.0

    # -- window bookkeeping
    def start(self, t: float, y: float) -> None:
        """Take the trial's first sample as the anchor of the first window.

        A one-sample segment is padded by (t - origin)/20 as the original pads it by t/20
        (its trials start at 0); measuring from the trial's first sample keeps the pad inside
        the data for any clock (e.g. ROS stamps).
        """
        self.ta = self.origin = t
        self.n = 1
        self.sx = self.sxx = self.sxy = 0.0
        self.sy, self.syy = y, y * y
        self.wmax = self.wmin = y
        self.last_t, self.last_y = t, y

    def _fit(self, n: float, sx: float, sxx: float, sy: float, syy: float, sxy: float) -> Fit:
        sxx_c = sxx - sx * sx / n
        sxy_c = sxy - sx * sy / n
        sstot = syy - sy * sy / n
        slope = div(sxy_c, sxx_c)
        ssres = sstot - slope * sxy_c
        cut = max(self.cut, n * self.floor2)
        if ssres < cut:
            ssres = 0.0
        if sstot < cut:
            sstot = 0.0
        r2 = 1.0 - div(ssres, sstot)
        if r2 != r2 or math.isinf(r2):
            r2 = 1.0
        return Fit(slope, r2, sy / n, sx / n)

    def _window_fit(self) -> Fit:
        return self._fit(self.n, self.sx, self.sxx, self.sy, self.syy, self.sxy)

    # -- the original loop, one iteration per chunk
    def push_chunks(self, tc, tl, st, stt, sy, syy, sty, ymax, ymin, yl) -> None:
        """Add full chunks (columns of :func:`chunk_stats`), testing the grown window after each.

        This is the hot loop: the window sums live in locals, the fit is inlined.
        """
        k, thr, cut0, floor2 = self.w, self.thr, self.cut, self.floor2
        n, sx, sxx, ssy, ssyy, sxy = self.n, self.sx, self.sxx, self.sy, self.syy, self.sxy
        ta, wmax, wmin, first = self.ta, self.wmax, self.wmin, self.first
        last_t, last_y = self.last_t, self.last_y
        segments = self.segments
        for j in range(len(tc)):
            prev_t, prev_y = last_t, last_y
            cst, csy = st[j], sy[j]
            test = True  # False: re-adding the chunk to a fresh window, no fit
            while True:
                d = tc[j] - ta
                sx += cst + k * d
                sxx += stt[j] + 2.0 * d * cst + k * d * d
                sxy += sty[j] + d * csy
                ssy += csy
                ssyy += syy[j]
                n += k
                if ymax[j] > wmax:
                    wmax = ymax[j]
                if ymin[j] < wmin:
                    wmin = ymin[j]
                last_t, last_y = tl[j], yl[j]
                if not test:
                    break
                # least-squares fit and R² of the window (spec §2.1 cut-offs, NaN/inf -> 1)
                sxx_c = sxx - sx * sx / n
                sxy_c = sxy - sx * ssy / n
                sstot = ssyy - ssy * ssy / n
                slope = sxy_c / sxx_c if sxx_c != 0.0 else div(sxy_c, sxx_c)
                ssres = sstot - slope * sxy_c
                cut = n * floor2
                if cut < cut0:
                    cut = cut0
                if ssres < cut:
                    ssres = 0.0
                if sstot < cut:
                    sstot = 0.0
                # 0/0 (NaN) or x/0 (inf) count as a perfect fit
                r2 = 1.0 - ssres / sstot if sstot != 0.0 else 1.0
                if r2 > thr:
                    first = False
                    break
                # close a segment with the failing fit's slope and line
                ybar, xbar = ssy / n, sx / n
                t_end = last_t if first else prev_t
                a = ybar + slope * (0.0 - xbar)
                b = ybar + slope * ((t_end - ta) - xbar)
                hi, lo = (a, b) if a >= b else (b, a)
                if t_end == ta:  # a one-sample segment: the original pads it by t/20
                    t_end += (t_end - self.origin) / 20
                segments.append(Primitive((hi + lo) / 2, hi, lo, ta, t_end, slope))
                if first:  # the very first window closes as a whole (samples 0..W)
                    first = False
                    ta, n, sx, sxx, sxy = last_t, 1, 0.0, 0.0, 0.0
                    ssy, ssyy, wmax, wmin = last_y, last_y * last_y, last_y, last_y
                    break
                # the new window: the boundary sample plus this chunk
                ta, n, sx, sxx, sxy = prev_t, 1, 0.0, 0.0, 0.0
                ssy, ssyy, wmax, wmin = prev_y, prev_y * prev_y, prev_y, prev_y
                test = False
        self.n, self.sx, self.sxx, self.sy, self.syy, self.sxy = n, sx, sxx, ssy, ssyy, sxy
        self.ta, self.wmax, self.wmin, self.first = ta, wmax, wmin, first
        self.last_t, self.last_y = last_t, last_y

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
            t_end += (t_end - self.origin) / 20
        return Primitive((hi + lo) / 2, hi, lo, t0, t_end, slope)


# --------------------------------------------------------------------------------- labels

_POSITIVE = ("pimp", "bpos", "mpos", "spos")  # at or above pimp, bpos, mpos, spos
_NEGATIVE = ("nimp", "bneg", "mneg", "sneg")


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
    labels = _POSITIVE if g >= 0 else _NEGATIVE
    for thr, label in zip((p, b, m, s), labels):
        if mag >= thr:
            return label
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


def _absorbed_label(p: Primitive, q: Primitive, amp_window: Sequence[float],
                    dur_window: Sequence[float]) -> str | None:
    """The label ``p`` keeps when the duration pass absorbs ``q`` into it; None: no merge."""
    if p.label in IMPULSE:
        return None
    if outside(div(abs(q.max - q.min), abs(p.max - p.min)), *amp_window):
        return None
    ratio = div(p.t_end - p.t_start, q.t_end - q.t_start)
    if ratio == 0.0 or math.isinf(ratio):
        return None
    if ratio > dur_window[1]:
        return p.label
    if ratio < dur_window[0]:
        return q.label
    return None


def duration_pass(prims: list[Primitive], amp_window: Sequence[float],
                  dur_window: Sequence[float]) -> list[Primitive]:
    """Absorb a much shorter neighbour of similar amplitude (spec §2.3.2), drop zero rows.

    A row absorbed by its left neighbour is all-zero and merges with nothing after it; a
    row that absorbed its right neighbour is not compared again."""
    for i in range(len(prims) - 1):
        p, q = prims[i], prims[i + 1]
        label = _absorbed_label(p, q, amp_window, dur_window)
        if label is not None:
            _absorb(p, q, label)
    return [p for p in prims if p.label]


def clean_primitives(raw: list[Primitive], amp_window: Sequence[float],
                     dur_window: Sequence[float]) -> list[Primitive]:
    """The primitive clean-up: label-run merging, one duration pass, zero rows removed."""
    return duration_pass(merge_label_runs(raw), amp_window, dur_window)


def settled_rows(rows: list[Primitive], n_final: int, amp_window: Sequence[float],
                 dur_window: Sequence[float]) -> int:
    """The largest ``j`` such that cleaning ``rows`` gives ``clean(rows[:j]) +
    clean(rows[j:])`` whatever rows come after the first ``n_final``; 0 if there is none.

    A split at the start ``j`` of a label run holds when the run before it is not merged
    with the run at ``j`` by the duration pass. That needs both runs complete: they end
    before the last of the ``n_final`` rows (whose run may still grow). Whether a run
    absorbs its right neighbour depends only on the two and on whether it was itself
    absorbed, so the flags are settled from the left.

    Args:
        rows: the labelled segments.
        n_final: how many of them are closed (they never change).
        amp_window, dur_window: the clean-up's amplitude and duration windows.
    """
    starts = [k for k in range(n_final) if k == 0 or rows[k].label != rows[k - 1].label]
    runs = [merge_label_runs(rows[a:b])[0] for a, b in zip(starts, starts[1:])]
    best, absorbed = 0, False
    for k in range(1, len(runs)):
        merges = not absorbed and _absorbed_label(runs[k - 1], runs[k], amp_window,
                                                  dur_window) is not None
        if not merges:
            best = starts[k]
        absorbed = merges
    return best
