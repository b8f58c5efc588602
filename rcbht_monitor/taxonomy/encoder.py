"""Streaming multi-axis RCBHT encoder: push samples and state transitions, snapshot any time.

Offline encoding is "push the whole trial, then finish": the same code path as online.
Samples are grouped into chunks of ``W`` (the segmenter's step); a full chunk is processed
at once, so the per-sample cost is O(1) amortised and blocks are vectorised with numpy.
"""

from __future__ import annotations

import math
from bisect import insort
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .behaviors import Behavior, behaviors
from .composites import MotionComposite, clean_composites
from .config import DomainSwitch, TaxonomyConfig, load_config
from .hlb import high_level
from .primitives import AxisSegmenter, Primitive, chunk_stats, gradient_label
from .settled import SettledAxis

MAX_ABS = 1e6  # N or N·m: larger samples are rejected as out of range


class EncoderInputError(ValueError):
    """A sample or state the encoder refuses (non-finite values, time going backwards...)."""


@dataclass
class AxisLayers:
    """Every layer of one axis: raw segments, cleaned primitives, MCs and LLBs."""

    segments: list[Primitive]
    primitives: list[Primitive]
    composites: list[MotionComposite]
    behaviors: list[Behavior]
    thresholds: tuple[float, float, float, float]


@dataclass
class Encoding:
    """A snapshot of the taxonomy of a trial (or of its prefix)."""

    axes: dict[str, AxisLayers]
    states: list[tuple[str, float]]
    state_vector: list[float]
    hlb: list[int]
    n_samples: int
    t_start: float
    t_end: float
    profile: str
    finished: bool = False
    notes: list[str] = field(default_factory=list)
    task_states: tuple[str, ...] = ()  # every state of the task, in order

    def intervals(self) -> list[tuple[str, float, float]]:
        """``(state, start, end)`` for every interval of the state vector."""
        sd = self.state_vector
        names = [s for s, _ in self.states] + [f"state{k}" for k in range(len(sd))]
        return [(names[k], sd[k], sd[k + 1]) for k in range(len(sd) - 1)]


class _OrderStats:
    """The k largest and k smallest samples seen so far, per axis (reference profile)."""

    def __init__(self, k: int, n_axes: int) -> None:
        self.k = k
        self.top: list[list[float]] = [[] for _ in range(n_axes)]  # ascending, k largest
        self.bottom: list[list[float]] = [[] for _ in range(n_axes)]  # ascending, k smallest

    def add_row(self, y: Sequence[float]) -> None:
        k = self.k
        for v, top, bottom in zip(y, self.top, self.bottom):
            if len(top) < k or v > top[0]:
                insort(top, v)
                if len(top) > k:
                    del top[0]
            if len(bottom) < k or v < bottom[-1]:
                insort(bottom, v)
                if len(bottom) > k:
                    del bottom[-1]

    def add(self, ys: np.ndarray) -> None:
        k = self.k
        for a in range(ys.shape[1]):
            col = ys[:, a]
            top = np.concatenate([self.top[a], col])
            bottom = np.concatenate([self.bottom[a], col])
            if len(top) > k:
                top = np.partition(top, len(top) - k)[len(top) - k:]
                bottom = np.partition(bottom, k - 1)[:k]
            self.top[a] = sorted(top.tolist())
            self.bottom[a] = sorted(bottom.tolist())

    def kth(self) -> tuple[list[float], list[float]]:
        """The k-th largest and k-th smallest per axis (fewer samples: the extreme seen)."""
        return [t[0] for t in self.top], [b[-1] for b in self.bottom]


def _chunk_of_rows(ts: list[float], rows: list[list[float]]) -> tuple:
    """:func:`chunk_stats` of one chunk of sample rows, all axes (same operation order)."""
    t0 = ts[0]
    dts = [t - t0 for t in ts]
    st = dts[0]
    stt = dts[0] * dts[0]
    for dt in dts[1:]:
        st = st + dt
        stt = stt + dt * dt
    first = rows[0]
    sy, syy = list(first), [v * v for v in first]
    sty = [dts[0] * v for v in first]
    ymax, ymin = list(first), list(first)
    for dt, row in zip(dts[1:], rows[1:]):
        for a, v in enumerate(row):
            sy[a] = sy[a] + v
            syy[a] = syy[a] + v * v
            sty[a] = sty[a] + dt * v
            if v > ymax[a]:
                ymax[a] = v
            if v < ymin[a]:
                ymin[a] = v
    return t0, ts[-1], st, stt, sy, syy, sty, ymax, ymin, rows[-1]


def domain(kth_largest: float, kth_smallest: float, switch: DomainSwitch) -> float:
    """The original's moment "domain": plot limits with 2 % margins, |1.02·y4| + |0.98·x4|."""
    m_hi, m_lo = switch.margins
    return abs(m_hi * kth_largest) + abs(m_lo * kth_smallest)


def trial_domains(wrench: np.ndarray, switch: DomainSwitch) -> np.ndarray:
    """The domain of every axis of a whole trial (``wrench`` shape (n, 6))."""
    stats = _OrderStats(switch.order_statistic, wrench.shape[1])
    stats.add(np.asarray(wrench, dtype=float))
    hi, lo = stats.kth()
    return np.array([domain(h, low, switch) for h, low in zip(hi, lo)])


class Encoder:
    """Streaming RCBHT encoder for the six wrench axes."""

    def __init__(self, config: TaxonomyConfig | None = None, profile: str | None = None) -> None:
        self.config = config or load_config(profile)
        cfg = self.config
        self.axes = cfg.axes
        self.w = cfg.window
        cut = cfg.profile.ss_cutoff or {}
        floor = cfg.profile.noise_floor or {}
        self._segs = [AxisSegmenter(self.w, float(cfg.prim["r2_threshold"]),
                                    float(cut.get(ax, cfg.prim["ss_cutoff"])),
                                    float(floor.get(ax, 0.0)))
                      for ax in self.axes]
        switch = cfg.profile.domain_switch
        self._order = _OrderStats(switch.order_statistic, len(self.axes)) if switch else None
        self._pend_t: list[float] = []
        self._pend_y: list[list[float]] = []
        self.states: list[tuple[str, float]] = []
        self.n = 0
        self.t_first = math.nan
        self.t_last = -math.inf
        self.finished = False

    # ------------------------------------------------------------------ input
    def push(self, t: float, wrench: Sequence[float]) -> None:
        """Add one sample ``(t, [Fx, Fy, Fz, Mx, My, Mz])``."""
        t = float(t)
        y = [float(v) for v in wrench]
        self._check(t, y)
        if self._order is not None:
            self._order.add_row(y)
        if self.n == 0:
            self._start(t, y)
            return
        self.n += 1
        self.t_last = t
        self._pend_t.append(t)
        self._pend_y.append(y)
        if len(self._pend_t) == self.w:
            tc, tl, st, stt, sy, syy, sty, hi, lo, yl = _chunk_of_rows(self._pend_t, self._pend_y)
            self._pend_t, self._pend_y = [], []
            shared = ([tc], [tl], [st], [stt])
            for a, seg in enumerate(self._segs):
                seg.push_chunks(*shared, [sy[a]], [syy[a]], [sty[a]], [hi[a]], [lo[a]], [yl[a]])

    def validate(self, t: float, wrench: Sequence[float]) -> None:
        """Raise :class:`EncoderInputError` if ``push(t, wrench)`` would refuse the sample."""
        self._check(float(t), [float(v) for v in wrench])

    def push_block(self, t: np.ndarray, wrench: np.ndarray) -> None:
        """Add many samples at once: ``t`` shape (n,), ``wrench`` shape (n, 6)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        y = np.asarray(wrench, dtype=float).reshape(len(t), len(self.axes))
        if len(t) == 0:
            return
        self._check_block(t, y)
        if self._order is not None:
            self._order.add(y)
        if self.n == 0:
            self._start(float(t[0]), y[0].tolist())
            t, y = t[1:], y[1:]
        if self._pend_t:
            t = np.concatenate([np.asarray(self._pend_t), t])
            y = np.concatenate([np.asarray(self._pend_y).reshape(-1, len(self.axes)), y])
            self.n -= len(self._pend_t)
        w = self.w
        n_chunks = len(t) // w
        rest = n_chunks * w
        self._pend_t = t[rest:].tolist()
        self._pend_y = y[rest:].tolist()
        self.n += len(t)
        if len(t):
            self.t_last = float(t[-1])
        if n_chunks == 0:
            return
        tt = t[:rest].reshape(n_chunks, w, 1)
        yy = y[:rest].reshape(n_chunks, w, len(self.axes))
        stats = chunk_stats([tt[:, j] for j in range(w)], [yy[:, j] for j in range(w)],
                            np.maximum, np.minimum)
        shared = [stats[i][:, 0].tolist() for i in range(4)]
        per_axis = [stats[i].T.tolist() for i in range(4, 10)]
        for a, seg in enumerate(self._segs):
            seg.push_chunks(*shared, *(col[a] for col in per_axis))

    def push_state(self, name: str, t: float) -> None:
        """Record that controller state ``name`` started at time ``t``."""
        if name not in self.config.states:
            raise EncoderInputError(f"unknown controller state {name!r}; task "
                                    f"{self.config.task.name!r} has {list(self.config.states)}")
        t = float(t)
        if not math.isfinite(t):
            raise EncoderInputError(f"state {name!r} has a non-finite start time {t}")
        self.states.append((name, t))

    def _start(self, t: float, y: list[float]) -> None:
        self.n = 1
        self.t_first = self.t_last = t
        for a, seg in enumerate(self._segs):
            seg.start(t, y[a])

    def _check(self, t: float, y: list[float]) -> None:
        if self.finished:
            raise EncoderInputError("the encoder has finished; start a new one for a new trial")
        if len(y) != len(self.axes):
            raise EncoderInputError(f"a wrench sample needs {len(self.axes)} values, got {len(y)}")
        if not (math.isfinite(t) and all(math.isfinite(v) for v in y)):
            raise EncoderInputError(f"non-finite sample at t={t}: {y} (NaN/inf samples are "
                                    "rejected, never encoded)")
        if any(abs(v) > MAX_ABS for v in y):
            raise EncoderInputError(f"sample out of range at t={t}: {y} (|value| > {MAX_ABS:g}, "
                                    "no force/torque sensor reads that)")
        if t <= self.t_last:
            raise EncoderInputError(f"sample time {t} does not increase (last {self.t_last})")

    def _check_block(self, t: np.ndarray, y: np.ndarray) -> None:
        if self.finished:
            raise EncoderInputError("the encoder has finished; start a new one for a new trial")
        bad = ~(np.isfinite(t) & np.isfinite(y).all(axis=1))
        if bad.any():
            j = int(np.argmax(bad))
            raise EncoderInputError(f"non-finite sample {j} of the block at t={t[j]} (NaN/inf "
                                    "samples are rejected, never encoded)")
        big = (np.abs(y) > MAX_ABS).any(axis=1)
        if big.any():
            j = int(np.argmax(big))
            raise EncoderInputError(f"sample {j} of the block out of range at t={t[j]} "
                                    f"(|value| > {MAX_ABS:g})")
        steps = np.diff(np.concatenate([[self.t_last], t]))
        if (steps <= 0).any():
            j = int(np.argmax(steps <= 0))
            raise EncoderInputError(f"sample time {t[j]} does not increase (sample {j} of the "
                                    "block)")

    # ----------------------------------------------------------------- output
    def thresholds(self) -> dict[str, tuple[float, float, float, float]]:
        """Gradient thresholds per axis now (reference profile: from the samples so far)."""
        prof = self.config.profile
        out = {ax: prof.thresholds[ax] for ax in self.axes}
        switch = prof.domain_switch
        if switch is None or self.n == 0:
            return out
        hi, lo = self._order.kth()
        for a, ax in enumerate(self.axes):
            if ax in switch.axes and domain(hi[a], lo[a], switch) < switch.below:
                out[ax] = tuple(v * switch.scale for v in out[ax])
        return out

    def state_vector(self) -> list[float]:
        """State start times with the last sample time appended when it differs (spec §1)."""
        return state_vector(self.states, self.t_first, self.t_last, self.n)

    def raw_segments(self) -> dict[str, list[Primitive]]:
        """Closed segments plus the open final one, labelled, per axis."""
        opened = self.open_segments()
        raw = {ax: seg.segments + ([opened[ax]] if opened[ax] else [])
               for ax, seg in zip(self.axes, self._segs)}
        return label_segments(raw, self.thresholds(), float(self.config.prim["tie_tolerance"]))

    def snapshot(self) -> Encoding:
        """Encode everything pushed so far (equal to the offline encoding of this prefix)."""
        return build_encoding(self.raw_segments(), self.thresholds(), self.states, self.n,
                              self.t_first, self.t_last, self.config, self.finished)

    def open_segments(self) -> dict[str, Primitive | None]:
        """The segment still open on each axis (unlabelled), as a snapshot would close it."""
        return {ax: seg.final_segment(self._pend_t, [row[a] for row in self._pend_y])
                for a, (ax, seg) in enumerate(zip(self.axes, self._segs))}

    def closed_count(self) -> dict[str, int]:
        """How many segments each axis has closed so far."""
        return {ax: len(seg.segments) for ax, seg in zip(self.axes, self._segs)}

    def closed_segments(self, axis: str) -> list[Primitive]:
        """The closed (unlabelled) segments of an axis; do not modify them."""
        return self._segs[self.axes.index(axis)].segments

    def finish(self) -> Encoding:
        """End the trial: no more samples; returns the final encoding."""
        self.finished = True
        return self.snapshot()


def state_vector(states: Sequence[tuple[str, float]], t_first: float, t_last: float,
                 n: int) -> list[float]:
    """State start times with the last sample time appended when it differs (spec §1)."""
    sd = [t for _, t in states] or [t_first]
    if n and sd[-1] != t_last:
        sd.append(t_last)
    return sd


def build_encoding(raw: dict[str, list[Primitive]], thresholds: dict[str, tuple],
                   states: Sequence[tuple[str, float]], n: int, t_first: float, t_last: float,
                   config: TaxonomyConfig, finished: bool = False,
                   settled: Mapping[str, SettledAxis] | None = None,
                   n_final: Mapping[str, int] | None = None) -> Encoding:
    """Every layer above the raw segments (labelled per axis), and the HLB vector.

    The streaming encoder's snapshot and the online composer node both end here, so they
    cannot disagree.

    Args:
        raw: the raw segments per axis.
        thresholds: each axis's labelling thresholds.
        states: ``(name, start time)`` of each state entered.
        n: the samples encoded.
        t_first, t_last: the first and the last sample's time.
        config: the taxonomy.
        finished: the trial has ended (else a snapshot of one going on).
        settled: what the composer has settled of each axis (updated here).
        n_final: how many of each axis's rows are closed segments (with ``settled``).
    """
    cfg = config
    sd = state_vector(states, t_first, t_last, n)
    rotation = sd[1] if len(sd) > 1 else None
    layers = {}
    for ax, segs in raw.items():
        keep = settled[ax] if settled is not None else SettledAxis(tuple(thresholds[ax]))
        prims, pairs = keep.lower_layers(segs, n_final[ax] if n_final else 0,
                                         tuple(thresholds[ax]), cfg.prim, cfg.mc)
        mcs = clean_composites(pairs, rotation, cfg.mc)
        llbs = behaviors(mcs, cfg.llb)
        layers[ax] = AxisLayers(segs, prims, mcs, llbs, tuple(thresholds[ax]))
    hlb = high_level({ax: lay.behaviors for ax, lay in layers.items()}, sd) if n > 1 else []
    return Encoding(layers, list(states), sd, hlb, n, t_first, t_last, cfg.profile.name, finished,
                    task_states=cfg.states)


def label_segments(raw: dict[str, list[Primitive]], thresholds: dict[str, tuple],
                   tol: float) -> dict[str, list[Primitive]]:
    """Copies of the raw segments labelled with the given per-axis thresholds."""
    out = {}
    for ax, rows in raw.items():
        out[ax] = [p.copy() for p in rows]
        for p in out[ax]:
            p.label = gradient_label(p.gradient, thresholds[ax], tol)
    return out


def encode(t: np.ndarray, wrench: np.ndarray, states: Sequence[tuple[str, float]] = (),
           config: TaxonomyConfig | None = None, profile: str | None = None) -> Encoding:
    """Offline encoding: push the whole trial, then finish."""
    enc = Encoder(config, profile)
    for name, ts in states:
        enc.push_state(name, ts)
    enc.push_block(t, wrench)
    return enc.finish()
