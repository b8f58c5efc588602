"""Property tests of the primitive layer and the streaming encoder, and of ``synthetic.py``.

No recorded data needed: the signals come from hypothesis and :mod:`rcbht_monitor.io.synthetic`.
Spec references are to ``../shared/RCBHT_SPEC.md`` §2.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from rcbht_monitor.io.synthetic import piecewise_linear, synthetic_trial
from rcbht_monitor.taxonomy import Encoder, encode, load_config, load_task
from rcbht_monitor.taxonomy.encoder import EncoderInputError
from rcbht_monitor.taxonomy.primitives import gradient_label

from conftest import NOISY_TASK

STATES = load_task().states
AXES = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
ONLINE = load_config("online").profile.thresholds
DT = 0.005
CFG = load_config("online").prim
R2_THR, SS_CUT, W = float(CFG["r2_threshold"]), float(CFG["ss_cutoff"]), int(CFG["window"])
PROFILES = ("online", "reference")
NOISY = load_config(None, NOISY_TASK)  # online with a noise floor
# RCBHT_PROPERTY_SCALE=10 runs 10x more examples (a deeper hunt than the default ~15 s)
SCALE = max(1, int(os.environ.get("RCBHT_PROPERTY_SCALE", "1")))
SLOW_OK = [HealthCheck.too_slow, HealthCheck.data_too_large]


def cases(n: int) -> settings:
    return settings(max_examples=n * SCALE, deadline=None, suppress_health_check=SLOW_OK)


def one_axis(t: np.ndarray, y: np.ndarray, axis: str, rest: float = 0.0) -> np.ndarray:
    """A wrench with ``y`` on ``axis`` and the constant ``rest`` on the other five."""
    w = np.full((len(t), 6), rest, dtype=float)
    w[:, AXES.index(axis)] = y
    return w


def bins(thr) -> list[tuple[str, float, float]]:
    """``(label, low, high)`` slope ranges of the 9 labels (impulses capped at 10 x pimp)."""
    p, b, m, s = thr
    pos = [("cons", 0.0, s), ("spos", s, m), ("mpos", m, b), ("bpos", b, p), ("pimp", p, 10 * p)]
    neg = {"spos": "sneg", "mpos": "mneg", "bpos": "bneg", "pimp": "nimp", "cons": "cons"}
    return pos + [(neg[lab], -hi, -lo) for lab, lo, hi in pos]


def seg_edges(segs) -> list[float]:
    return [s.t_start for s in segs[1:]]


# ----------------------------------------------------------------- 1. labels match slope bins

@st.composite
def ramp_case(draw, axis: str):
    thr = ONLINE[axis]
    label, lo, hi = draw(st.sampled_from(bins(thr)))
    # at least 5 % away from every threshold (the cons bin may include 0 itself)
    a, b = (abs(lo), abs(hi)) if lo >= 0 else (abs(hi), abs(lo))
    low = 0.0 if a == 0.0 else 1.05 * a
    mag = draw(st.floats(low, 0.95 * b))
    slope = math.copysign(mag, lo if lo < 0 else 1.0)
    n = draw(st.integers(200, 2000))  # 1 .. 10 s
    y0 = draw(st.floats(-20, 20))
    t0 = draw(st.sampled_from([0.0, 3.77, 41.0]))
    return label, slope, n, y0, t0


@pytest.mark.parametrize("axis", ["Fx", "My"])
@given(data=st.data())
@cases(400)
def test_ramp_labels_match_slope_bin(axis, data):
    label, slope, n, y0, t0 = data.draw(ramp_case(axis))
    t = t0 + np.arange(n) * DT
    y = y0 + slope * (t - t0)
    enc = encode(t, one_axis(t, y, axis, rest=0.5), profile="online")
    segs = enc.axes[axis].segments
    assert segs
    assert gradient_label(slope, ONLINE[axis]) == label
    for s in segs:
        assert s.label == label, (slope, s)
        assert math.isclose(s.gradient, slope, rel_tol=1e-6, abs_tol=1e-9), (slope, s.gradient)


# -------------------------------------------------------- 2. boundaries fall near the breaks
#
# The growing window finds a break late when the next piece is not much steeper: after L s of
# slope s1 the window keeps R² > 0.9 for roughly L * |s1 / s2| s (a knee 30 -> 0.5 N/s after 1 s
# is found 0.6 s late; a V 30 -> -30 N/s 0.25 s late, see test_knee_is_found_late_as_specified).
# And a closed segment keeps the slope of the *failing* fit, which includes up to 10 samples of
# the next piece: with a 30-40x steeper next piece the slope is off by a factor 0.47 .. 1.52.
# Both are the specified algorithm (spec §2.1). So the breaks here are "steepening" ones: each
# piece is 30-40x steeper than the one before, with magnitudes chosen so that this bias keeps
# the label; chains run cons -> s* -> impulse -> opposite impulse (2 to 4 consecutive levels).

@st.composite
def steepening_chain(draw):
    axis = draw(st.sampled_from(["Fx", "Fz", "Mx", "My"]))
    s_unit = ONLINE[axis][3]  # spos threshold: 1 N/s or 0.1 N·m/s
    first = draw(st.integers(0, 2))
    n = draw(st.integers(2, 4 - first))
    sign = st.sampled_from([-1.0, 1.0])
    slopes: list[float] = []
    for level in range(first, first + n):
        if level == 0:
            s = draw(st.floats(0.0, 0.03)) * s_unit * draw(sign)
        elif level == 1:
            s = draw(st.floats(5.5, 14.0)) * s_unit * draw(sign)
        elif level == 2:
            mag = (abs(slopes[-1]) * draw(st.floats(30, 40)) if slopes
                   else draw(st.floats(165, 560)) * s_unit)
            s = mag * draw(sign)
        else:
            s = -math.copysign(abs(slopes[-1]) * draw(st.floats(30, 40)), slopes[-1])
        slopes.append(s)
    samples = draw(st.lists(st.integers(100, 200), min_size=n, max_size=n))  # 0.5 .. 1 s
    breaks = list(np.cumsum(samples) * DT)
    y0 = draw(st.floats(-10, 10)) * s_unit
    seed = draw(st.integers(0, 2**31))
    return axis, breaks, slopes, y0, seed


@given(case=steepening_chain())
@cases(400)
def test_boundaries_near_true_breaks(case):
    axis, breaks, slopes, y0, seed = case
    thr = ONLINE[axis]
    sigma = 1e-3 * thr[3]  # 1e-3 of the signal scale (the spos threshold over 1 s)
    t, y = piecewise_linear(breaks, slopes, y0=y0, noise=sigma, seed=seed)
    lay = encode(t, one_axis(t, y, axis), profile="online").axes[axis]
    edges = seg_edges(lay.segments)
    for b in breaks[:-1]:
        near = min((abs(e - b) for e in edges), default=math.inf)
        assert near <= 0.05 + 1e-9, f"no boundary within 50 ms of the break at {b:.3f} s"
    starts = [0.0, *breaks[:-1]]
    for lo, hi, s in zip(starts, breaks, slopes):
        mid = (lo + hi) / 2
        found = [p for p in lay.primitives if p.t_start <= mid <= p.t_end]
        want = gradient_label(s, thr)
        assert found and all(p.label == want for p in found), \
            (mid, s, want, [(p.label, p.gradient) for p in found])


# An independent, literal implementation of spec §2.1 (O(n²), refits every window with numpy)
# shows that the late breaks above are the algorithm, not the port.

def _naive_fit(t: np.ndarray, y: np.ndarray, floor: float = 0.0
               ) -> tuple[float, float, bool]:
    x = t - t[0]
    xc, yc = x - x.mean(), y - y.mean()
    sxx, sxy, sstot = float(xc @ xc), float(xc @ yc), float(yc @ yc)
    slope = sxy / sxx
    ssres = float(((yc - slope * xc) ** 2).sum())
    cut = max(SS_CUT, len(t) * floor**2)  # the profile's noise floor (0: the original)
    near = abs(ssres - cut) < 1e-9 or abs(sstot - cut) < 1e-9
    ssres = 0.0 if ssres < cut else ssres
    sstot = 0.0 if sstot < cut else sstot
    if sstot == 0.0:
        r2 = 1.0  # 0/0 or x/0: NaN or -inf, replaced by 1 (spec §2.1)
    else:
        r2 = 1.0 - ssres / sstot
    return slope, r2, near or abs(r2 - R2_THR) < 1e-9


def naive_segments(t: np.ndarray, y: np.ndarray, floor: float = 0.0
                   ) -> tuple[list[tuple[float, float, float]], bool]:
    """``(t_start, t_end, slope)`` per segment, spec §2.1 word by word (0-based indices), with
    the sums of squares below ``max(ss_cutoff, n floor²)`` as 0."""
    n, out, ws, i, tie = len(t), [], 0, 0, False
    while i < n - 1:
        j, last = i + W, False
        if j > n - 1:
            j, last = n - 1, True
        slope, r2, near = _naive_fit(t[ws:j + 1], y[ws:j + 1], floor)
        tie = tie or near
        if r2 > R2_THR:
            i += W
        elif not last:
            if i == 0:  # the very first window closes as a whole
                out.append((0, j, slope))
                ws = i = j
            else:
                out.append((ws, i, slope))
                ws, i = i, i + W
        if last:
            i = n - 1
    if n - 1 > ws:
        out.append((ws, n - 1, _naive_fit(t[ws:], y[ws:], floor)[0]))
    # tStart == tEnd -> tEnd += tEnd/20 (spec §2.1 "effectively unreachable": see the tiling test)
    return [(t[a], t[b] if b > a else t[b] + t[b] / 20, s) for a, b, s in out], tie


@given(n_pieces=st.integers(1, 5), seed=st.integers(0, 2**31),
       noise=st.sampled_from([0.0, 1e-3, 0.01, 0.05]),
       cfg=st.sampled_from([*(load_config(p) for p in PROFILES), NOISY]))
@cases(300)
def test_segments_equal_literal_spec(n_pieces, seed, noise, cfg):
    rng = np.random.default_rng(seed)
    samples = rng.integers(5, 120, n_pieces)
    slopes = rng.choice([-1.0, 1.0], n_pieces) * 10 ** rng.uniform(-2, 2.5, n_pieces)
    t, y = piecewise_linear(np.cumsum(samples) * DT, slopes, noise=noise, seed=seed)
    floor = (cfg.profile.noise_floor or {}).get("Fx", 0.0)
    want, tie = naive_segments(t, y, floor)
    assume(not tie)
    got = encode(t, one_axis(t, y, "Fx"), config=cfg).axes["Fx"].segments
    assert [(s.t_start, s.t_end) for s in got] == [(a, b) for a, b, _ in want]
    for s, (_, _, slope) in zip(got, want):
        assert math.isclose(s.gradient, slope, rel_tol=1e-6, abs_tol=1e-9)


def test_knee_is_found_late_as_specified():
    """Slope 30 then 0.5 N/s (a knee), break at 1 s: the boundary comes 0.6 s late, per spec."""
    t, y = piecewise_linear([1.0, 2.0], [30.0, 0.5])
    segs = encode(t, one_axis(t, y, "Fx"), profile="reference").axes["Fx"].segments
    want, _ = naive_segments(t, y)
    assert [(s.t_start, s.t_end) for s in segs] == [(a, b) for a, b, _ in want]
    assert seg_edges(segs) == [pytest.approx(1.6)]


# ------------------------------------------------------------------ 3. any finite input encodes

def _check_tiling(segs, t):
    assert segs[0].t_start == t[0]
    assert segs[-1].t_end == t[-1]
    for k in range(len(segs) - 1):
        a, b = segs[k], segs[k + 1]
        if b.t_start == a.t_start:
            # spec §2.1: a failing first window closes samples 0..5; if the next window (5..10)
            # fails too, the segment is the single sample 5, padded by (t - t0)/20 (the
            # original's t/20 for trials that start at 0), so it stays inside the data
            assert k == 1 and a.t_start == segs[0].t_end == t[W], (k, a, b)
            assert a.t_end == a.t_start + (a.t_start - t[0]) / 20, (k, a, b)
            assert a.t_end <= t[-1]
            continue
        assert a.t_end == b.t_start, (k, a, b)


@st.composite
def finite_trial(draw, t0s=(0.0,)):
    n = draw(st.integers(1, 400))
    w = draw(arrays(np.float64, (n, 6),
                    elements=st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)))
    t0 = draw(st.sampled_from(t0s))
    t = t0 + np.arange(n) * DT
    k = draw(st.integers(0, 4))
    times = sorted(draw(st.lists(st.floats(t0, t[-1] + 1.0), min_size=k, max_size=k)))
    states = [(STATES[0], t0)] + list(zip(STATES[1:], times[1:])) if k else []
    return t, w, states


def _encodes_and_tiles(t, w, states):
    for profile in PROFILES:
        enc = encode(t, w, states, profile=profile)
        assert enc.n_samples == len(t)
        if len(t) >= 2:
            for ax in AXES:
                _check_tiling(enc.axes[ax].segments, t)
            assert len(enc.hlb) == len(enc.state_vector) - 1


@given(case=finite_trial())
@cases(600)
def test_any_finite_input_encodes_and_tiles(case):
    """Times from 0, as in every recorded trial."""
    _encodes_and_tiles(*case)


def _offset_bug_case():
    """16 samples from t0 = 0.98 s: Fx is 38 at sample 4 and -8 at sample 10, 0 elsewhere."""
    t = 0.98 + np.arange(16) * DT
    w = np.zeros((16, 6))
    w[4, 0], w[10, 0] = 38.0, -8.0
    return t, w, []


def test_finite_input_with_time_offset_minimal():
    """Regression: the one-sample pad once measured t/20 from the clock's zero and ended past
    the data (here 1.05525 > 1.055 s), which made the HLB layer raise."""
    _encodes_and_tiles(*_offset_bug_case())


@given(case=finite_trial(t0s=(0.005, 12.345, 1.7e9)))
@example(case=_offset_bug_case())
@cases(100)
def test_any_finite_input_with_time_offset_encodes_and_tiles(case):
    """Times from t0 > 0 (e.g. a live stream's clock): the same property."""
    _encodes_and_tiles(*case)


# ----------------------------------------------------------- 4. NaN/inf never propagate

def _prefix_encoder(profile, n, seed):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    w = np.cumsum(rng.normal(0, 0.3, (n, 6)), axis=0)
    enc = Encoder(profile=profile)
    if n:
        enc.push_block(t, w)
    return enc, (t[-1] if n else -1.0)


def _same(a, b) -> bool:
    if a.n_samples == 0:  # t_start is NaN: compare everything else
        return (a.n_samples, a.axes, a.states, a.hlb) == (b.n_samples, b.axes, b.states, b.hlb)
    return a == b


@given(profile=st.sampled_from(PROFILES), n=st.integers(0, 60), seed=st.integers(0, 1000),
       bad=st.sampled_from([math.nan, math.inf, -math.inf]), where=st.integers(0, 6),
       block=st.integers(1, 12), pos=st.integers(0, 11))
@cases(200)
def test_non_finite_samples_rejected_encoder_unchanged(profile, n, seed, bad, where, block, pos):
    enc, t_last = _prefix_encoder(profile, n, seed)
    before = enc.snapshot()
    row = [0.1, 0.2, 0.3, 0.01, 0.02, 0.03]
    t_new = t_last + DT
    if where == 6:
        t_bad, row_bad = bad, row
    else:
        t_bad, row_bad = t_new, list(row)
        row_bad[where] = bad
    with pytest.raises(EncoderInputError, match="non-finite"):
        enc.push(t_bad, row_bad)
    assert _same(enc.snapshot(), before)
    tb = t_new + np.arange(block) * DT
    wb = np.tile(row, (block, 1))
    j = pos % block
    if where == 6:
        tb[j] = bad
    else:
        wb[j, where] = bad
    with pytest.raises(EncoderInputError, match="non-finite"):
        enc.push_block(tb, wb)
    assert _same(enc.snapshot(), before)
    # still usable, and the same as an encoder that never saw the bad samples
    ok_t = t_new + np.arange(7) * DT
    ok_w = np.tile(row, (7, 1))
    enc.push_block(ok_t, ok_w)
    ref, _ = _prefix_encoder(profile, n, seed)
    ref.push_block(ok_t, ok_w)
    assert enc.snapshot() == ref.snapshot()


@given(profile=st.sampled_from(PROFILES), n=st.integers(1, 60), seed=st.integers(0, 1000),
       back=st.sampled_from([0.0, DT / 2, DT, 1.0]), block=st.integers(1, 12),
       pos=st.integers(0, 11))
@cases(200)
def test_non_increasing_time_rejected_encoder_unchanged(profile, n, seed, back, block, pos):
    enc, t_last = _prefix_encoder(profile, n, seed)
    before = enc.snapshot()
    row = [0.1, 0.2, 0.3, 0.01, 0.02, 0.03]
    with pytest.raises(EncoderInputError, match="does not increase"):
        enc.push(t_last - back, row)
    assert enc.snapshot() == before
    tb = t_last + (1 + np.arange(block)) * DT
    j = pos % block
    tb[j] = (tb[j - 1] if j else t_last) - back  # equal to or before the previous sample
    with pytest.raises(EncoderInputError, match="does not increase"):
        enc.push_block(tb, np.tile(row, (block, 1)))
    assert enc.snapshot() == before


# ------------------------------------------------------------- 5. exact ties at a threshold

@pytest.mark.parametrize("g, thr, want", [
    (0.9999999999999, (70, 46, 23, 1), "spos"),
    (1.0000000000001, (70, 46, 23, 1), "spos"),
    (1.0, (70, 46, 23, 1), "spos"),
    (0.999, (70, 46, 23, 1), "cons"),
    (-0.9999999999999, (70, 46, 23, 1), "sneg"),
    (-1.0000000000001, (70, 46, 23, 1), "sneg"),
    (22.9999999999999, (70, 46, 23, 1), "mpos"),
    (23.0000000000001, (70, 46, 23, 1), "mpos"),
    (-22.9999999999999, (70, 46, 23, 1), "mneg"),
    (45.9999999999999, (70, 46, 23, 1), "bpos"),
    (69.9999999999999, (70, 46, 23, 1), "pimp"),
    (-70.0, (70, 46, 23, 1), "nimp"),
    (-69.9999999999999, (70, 46, 23, 1), "nimp"),
    (0.0999999999999999, (7, 4.6, 2.3, 0.1), "spos"),
    (-0.0999999999999999, (7, 4.6, 2.3, 0.1), "sneg"),
    (2.2999999999999, (7, 4.6, 2.3, 0.1), "mpos"),
    (4.5999999999999, (7, 4.6, 2.3, 0.1), "bpos"),
    (6.9999999999999, (7, 4.6, 2.3, 0.1), "pimp"),
    (0.0, (70, 46, 23, 1), "cons"),
    (-0.0, (70, 46, 23, 1), "cons"),
])
def test_gradient_label_ties(g, thr, want):
    assert gradient_label(g, thr) == want


TIE_LABELS = {0: ("pimp", "nimp"), 1: ("bpos", "bneg"), 2: ("mpos", "mneg"), 3: ("spos", "sneg")}


@given(axis=st.sampled_from(["Fx", "Fz", "Mx", "My"]), which=st.integers(0, 3),
       sign=st.sampled_from([1, -1]), k0=st.integers(0, 16800), n=st.integers(11, 1200),
       y0=st.integers(-5000, 5000))
@cases(300)
def test_quantised_ramp_at_a_threshold_gets_the_upper_label(axis, which, sign, k0, n, y0):
    """Text-like data (t with 3 decimals, y with 3-4) whose exact slope is a threshold."""
    thr = ONLINE[axis][which]
    digits = 3 if axis.startswith("F") else 4
    step = round(thr * DT, digits)  # exact in decimal: 0.005 N per sample is 1 N/s
    k = np.arange(k0, k0 + n)
    t = np.array([float(f"{DT * v:.3f}") for v in k])
    y = np.array([float(f"{(y0 + sign * v) * step:.{digits}f}") for v in k - k0])
    lay = encode(t, one_axis(t, y, axis), profile="online").axes[axis]
    want = TIE_LABELS[which][0 if sign > 0 else 1]
    assert [s.label for s in lay.segments] == [want] * len(lay.segments)
    assert all(math.isclose(s.gradient, sign * thr, rel_tol=1e-9) for s in lay.segments)


@pytest.mark.parametrize("axis, slope, want", [("Fx", 1.0, "spos"), ("Fx", -1.0, "sneg"),
                                               ("Fx", 23.0, "mpos"), ("Fz", -23.0, "mneg"),
                                               ("My", 0.1, "spos"), ("My", -0.1, "sneg")])
def test_quantised_ramp_examples(axis, slope, want):
    k = np.arange(400)
    t = np.array([float(f"{DT * v:.3f}") for v in k])
    y = np.array([float(f"{slope * DT * v:.4f}") for v in k])
    segs = encode(t, one_axis(t, y, axis), profile="online").axes[axis].segments
    assert [s.label for s in segs] == [want]


# ------------------------------------------------------ 6. streaming equals offline (blocks)

def _layers(enc):
    return ({ax: (lay.segments, lay.primitives, lay.composites, lay.behaviors, lay.thresholds)
             for ax, lay in enc.axes.items()}, enc.hlb, enc.state_vector, enc.n_samples)


@given(profile=st.sampled_from([*PROFILES, "noisy"]), n=st.integers(2, 400),
       seed=st.integers(0, 2**31), cuts=st.lists(st.integers(1, 399), max_size=12, unique=True),
       n_states=st.integers(0, 4))
@example(profile="reference", n=106, seed=202, cuts=[1], n_states=0)  # a 1-sample first block
@cases(300)
def test_streaming_equals_blocks(profile, n, seed, cuts, n_states):
    cfg = NOISY if profile == "noisy" else load_config(profile)
    rng = np.random.default_rng(seed)
    t = 0.005 * np.arange(n)
    w = np.cumsum(rng.normal(0, 1, (n, 6)) * [0.5, 0.5, 0.5, 0.05, 0.05, 0.05], axis=0)
    w += rng.normal(0, 1, (n, 6)) * [0.02, 0.02, 0.02, 0.002, 0.002, 0.002]
    states = list(zip(STATES[:n_states], np.sort(rng.uniform(0, t[-1], n_states))))
    if states:
        states[0] = (STATES[0], 0.0)
    bounds = [0, *sorted(c for c in cuts if c < n), n]
    one, blocks = Encoder(cfg), Encoder(cfg)
    for name, ts in states:
        one.push_state(name, ts)
        blocks.push_state(name, ts)
    j = 0
    for a, b in zip(bounds[:-1], bounds[1:]):
        blocks.push_block(t[a:b], w[a:b])
        while j < b:
            one.push(t[j], w[j])
            j += 1
        if b >= 2:  # every prefix agrees, not just the end
            assert _layers(one.snapshot()) == _layers(blocks.snapshot())
    assert _layers(one.finish()) == _layers(blocks.finish())
    assert _layers(encode(t, w, states, config=cfg)) == _layers(blocks.snapshot())


# -------------------------------------------------------------------------- synthetic.py

def test_piecewise_linear_shape_and_values():
    t, y = piecewise_linear([1.0, 1.5, 3.0], [2.0, -4.0, 0.5], y0=1.0)
    assert len(t) == len(y) == 601 and t[0] == 0.0 and t[-1] == 3.0
    assert np.allclose(np.diff(t), DT)
    assert y[0] == 1.0 and y[200] == pytest.approx(3.0) and y[300] == pytest.approx(1.0)
    assert y[-1] == pytest.approx(1.75)
    t2, y2 = piecewise_linear([1.0, 1.5, 3.0], [2.0, -4.0, 0.5], y0=1.0, noise=0.01, seed=4)
    _, y3 = piecewise_linear([1.0, 1.5, 3.0], [2.0, -4.0, 0.5], y0=1.0, noise=0.01, seed=4)
    assert np.array_equal(t2, t) and np.array_equal(y2, y3) and not np.array_equal(y2, y)
    assert np.std(y2 - y) == pytest.approx(0.01, rel=0.2)
    with pytest.raises(ValueError):
        piecewise_linear([1.0, 0.5], [1.0, 2.0])
    with pytest.raises(ValueError):
        piecewise_linear([1.0], [1.0, 2.0])


@pytest.mark.parametrize("kind", ["success", "failure"])
def test_synthetic_trial_deterministic_and_shaped(kind):
    a, b, c = synthetic_trial(kind, 7), synthetic_trial(kind, 7), synthetic_trial(kind, 8)
    assert np.array_equal(a.t, b.t) and np.array_equal(a.wrench, b.wrench)
    assert a.state_entries == b.state_entries
    assert not np.array_equal(a.wrench, c.wrench)
    assert a.name == f"synthetic-{kind}-7" and a.dataset == "SYNTHETIC" and a.path is None
    assert a.outcome == kind
    assert a.wrench.shape == (len(a.t), 6) and np.isfinite(a.wrench).all()
    assert np.allclose(np.diff(a.t), DT) and a.t[0] == 0.0
    forces, moments = np.abs(a.wrench[:, :3]).max(), np.abs(a.wrench[:, 3:]).max()
    assert 3.0 < forces < 30.0 and 0.1 < moments < 3.0
    if kind == "success":
        assert a.t[-1] == pytest.approx(10.0) and len(a.state_entries) == 4
        assert [n for n, _ in a.states()] == list(STATES)
        assert a.state_entries[0] == 0.0
        assert a.state_entries == sorted(a.state_entries)
        for got, want in zip(a.state_entries, (0.0, 3.8, 8.3, 9.0)):
            assert abs(got - want) <= 0.05 + 1e-9
    else:
        assert a.t[-1] == pytest.approx(4.5) and a.state_entries == [0.0]


@pytest.mark.parametrize("kind", ["success", "failure"])
@pytest.mark.parametrize("profile", PROFILES)
def test_synthetic_trial_encodes(kind, profile):
    trial = synthetic_trial(kind, seed=1)
    enc = encode(trial.t, trial.wrench, trial.states(), profile=profile)
    assert enc.n_samples == len(trial.t)
    assert len(enc.hlb) == len(trial.state_entries)
    assert all(enc.axes[ax].behaviors for ax in AXES)


def test_synthetic_trial_duration_and_kind():
    short = synthetic_trial("success", seed=2, duration=5.0)
    assert short.t[-1] == pytest.approx(5.0) and len(short.state_entries) == 4
    assert short.state_entries[-1] < 5.0
    with pytest.raises(ValueError):
        synthetic_trial("maybe")


def test_reference_thresholds_after_a_one_sample_block():
    """The minimal case of the example above: My's 4th largest sample after blocks 1 + 9."""
    t = np.arange(10) * DT
    w = np.zeros((10, 6))
    w[:, 4] = [2.0, 1.9, 1.0, 0.5, -0.9, -0.9, -0.9, -0.9, 0.0, 0.0]
    blocks = Encoder(profile="reference")
    blocks.push_block(t[:1], w[:1])
    blocks.push_block(t[1:], w[1:])
    # 4th largest 0.5, 4th smallest -0.9: domain 1.02*0.5 + 0.98*0.9 = 1.392 < 1.9 -> scaled
    assert blocks.thresholds()["My"] == encode(t, w, profile="reference").axes["My"].thresholds
    assert blocks.thresholds()["My"][3] == pytest.approx(0.1)


def _bin_means_by_mask(t, y):
    """The definition: mask the samples of each GRID bin (an empty bin takes the last sample
    before it, or the last sample when the bin lies past the data)."""
    from rcbht_monitor.features.pattern import GRID

    out = np.empty((len(GRID) - 1, y.shape[1]))
    for k in range(len(GRID) - 1):
        m = (t >= GRID[k]) & (t < GRID[k + 1])
        if m.any():
            out[k] = y[m].mean(0)
        else:
            j = int(np.searchsorted(t, GRID[k])) - 1
            out[k] = y[max(j, 0)] if GRID[k] < t[-1] else y[-1]
    return out


@cases(40)
@given(st.lists(st.floats(2.5, 4.2, allow_nan=False), min_size=1, max_size=300),
       st.integers(0, 2**32 - 1))
@example([2.9, 2.9, 2.91, 3.0], 0)  # samples on bin edges, a repeated stamp
def test_pattern_bins_equal_their_mask_definition(times, seed):
    """The slice-based bin means equal the mask-by-mask definition up to the order of the
    additions (sorted times with repeats, empty bins, data ending inside the grid)."""
    from rcbht_monitor.features.pattern import _bin_means

    t = np.sort(np.round(np.asarray(times), 3))
    y = np.random.default_rng(seed).normal(size=(len(t), 6))
    np.testing.assert_allclose(_bin_means(t, y), _bin_means_by_mask(t, y), rtol=1e-12,
                               atol=1e-15)


def in_window(s, e, w0, w1):
    """The membership rule: overlap, or a zero-length element where it lies."""
    return np.where(e <= s, (w0 <= s) & (s <= w1), (s < w1) & (e > w0))


_TIMES = st.sampled_from([0.0, 0.5, 1.0, 1.5, 2.0, -0.0, math.nan])  # ties on window edges
_VALUES = st.one_of(st.floats(-5, 5), st.just(math.nan))


@cases(60)
@given(st.lists(st.tuples(_TIMES, _TIMES, _TIMES, _TIMES, _VALUES, _VALUES,
                          st.sampled_from(["bpos", "cons", "a", "k", "FX", "N", "other"])),
                max_size=40),
       st.lists(st.tuples(_TIMES, _TIMES), min_size=1, max_size=5))
def test_window_counts_equal_the_mask_definition(rows, bounds):
    """The summary's counts and ranges (compiled loops of ``taxonomy/windows.py``) equal
    the window-membership rule of ``features.py`` as numpy masks, rows of zero length, on
    window edges and with NaN times or values included."""
    from rcbht_monitor.features.counts import _COLUMNS, _COUNTERS, LAYER_LABELS
    from rcbht_monitor.taxonomy import Behavior, MotionComposite, Primitive
    from rcbht_monitor.taxonomy.windows import segment_ranges

    w0, w1 = [float(a) for a, _ in bounds], [float(b) for _, b in bounds]
    a, b = np.array(w0)[:, None], np.array(w1)[:, None]
    prims = [Primitive(0.0, hi, lo, t1, t2, 0.0, lab) for t1, t2, _, _, hi, lo, lab in rows]
    mcs = [MotionComposite(lab, 0.0, 0.0, 0.0, "", "", t1, t2, t3, t4, 0.0)
           for t1, t2, t3, t4, _, _, lab in rows]
    llbs = [Behavior(lab, *[0.0] * 9, 0, 0, t1, t2, t3, t4, 0.0)
            for t1, t2, t3, t4, _, _, lab in rows]
    spans = {"segments": (prims, [(r[0], r[1]) for r in rows]),
             "primitives": (prims, [(r[0], r[1]) for r in rows]),
             "composites": (mcs, [(r[0], r[3]) for r in rows]),
             "behaviors": (llbs, [(min(r[:4]), max(r[:4])) if not any(map(math.isnan, r[:4]))
                                  else (math.nan, math.nan) for r in rows])}
    for layer, (objs, se) in spans.items():
        got = [[0] * len(LAYER_LABELS[layer]) for _ in bounds]
        _COUNTERS[layer](objs, _COLUMNS[layer], w0, w1, got)
        s, e = (np.array([x[k] for x in se], float) for k in (0, 1))
        mask = in_window(s, e, a, b).reshape(len(bounds), len(rows))
        cols = np.array([_COLUMNS[layer].get(r[6], -1) for r in rows], int)
        want = [np.bincount(cols[m & (cols >= 0)], minlength=len(LAYER_LABELS[layer])).tolist()
                for m in mask]
        assert got == want, layer
    hi, lo = np.array([r[4] for r in rows], float), np.array([r[5] for r in rows], float)
    mask = in_window(np.array([r[0] for r in rows], float),
                     np.array([r[1] for r in rows], float), a, b).reshape(len(bounds), -1)
    want = np.where(mask.any(1), np.where(mask, hi, -np.inf).max(1, initial=-np.inf)
                    - np.where(mask, lo, np.inf).min(1, initial=np.inf), 0.0)
    np.testing.assert_array_equal(segment_ranges(prims, w0, w1), want)
