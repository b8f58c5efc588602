"""Failure-pattern features: what the Approach state says about *why* a trial fails.

The features are the wrench just *before first contact*, where the deviation shows as a slow
drift of Fy and Mz and a shifted contact time (label-count features carry little of it; the
accuracy of the model on them is in the ``rcbht evaluate --protocol cv`` report):

- offset removal: the mean of each axis over 0.5-1.0 s is subtracted;
- first contact ``tc``: the first sample after 2.5 s whose force deviates by more than 0.25 N
  from a straight-line fit of the force over 1.0-2.5 s;
- 10 ms bin means of the offset-removed wrench on the fixed grid 2.9-3.9 s, using only the
  samples up to ``tc - 0.02`` s (later bins hold the last value), plus ``tc``.

The grid is in seconds from the trial start and fits the HIRO side approach (contact near
3.5 s); other set-ups need their own grid. Only Approach samples are used (those before the
rotation start), so the online segmenter computes the same numbers from its own buffer.
"""

from __future__ import annotations

import numpy as np

FEATURES = "pre-contact wrench, 10 ms bins on 2.9-3.9 s, + contact time (v2)"
OFFSET = (0.5, 1.0)
BASELINE = (1.0, 2.5)
CONTACT_N = 0.25
GRID = np.round(np.arange(2.9, 3.9 + 1e-9, 0.01), 6)
GAP = 0.02
N_FEATURES = 6 * (len(GRID) - 1) + 1


def contact_time(t: np.ndarray, w: np.ndarray) -> float:
    """First sample after the baseline window whose force leaves its baseline line."""
    m = (t >= BASELINE[0]) & (t <= BASELINE[1])
    if m.sum() < 2:
        return float(t[-1])
    A = np.c_[np.ones(m.sum()), t[m]]
    coef, *_ = np.linalg.lstsq(A, w[m, :3], rcond=None)
    dev = np.linalg.norm(w[:, :3] - (coef[0] + np.outer(t, coef[1])), axis=1)
    idx = np.flatnonzero((t > BASELINE[1]) & (dev > CONTACT_N))
    return float(t[idx[0]]) if len(idx) else float(t[-1])


def _bin_means(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Mean of ``y`` over each ``GRID`` bin ``[g_k, g_k+1)`` of the ascending times ``t``; an
    empty bin takes the last sample before it (the last sample past the data). Each bin is a
    contiguous slice, summed by one ``add.reduceat`` and divided by its count: the mean of
    the bin up to the order of the additions (last bits), at a fifth of the cost of a mean
    per bin (it runs on the segmenter's path at the end of Approach; online and offline both
    call it, so they agree bit for bit)."""
    starts = np.searchsorted(t, GRID, side="left")  # first sample at or after each edge
    i0, i1 = starts[:-1], starts[1:]
    full = i1 > i0
    out = np.empty((len(GRID) - 1, y.shape[1]))
    if full.any():
        sums = np.add.reduceat(y[: i1[full][-1]], i0[full], axis=0)
        out[full] = sums / (i1 - i0)[full][:, None]
    empty = ~full
    before = np.maximum(i0[empty] - 1, 0)
    out[empty] = y[np.where(GRID[:-1][empty] < t[-1], before, len(y) - 1)]
    return out


def signal_features(t: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The pattern features of the Approach samples ``t`` (s from the trial start), ``w``."""
    t = np.asarray(t, float)
    w = np.asarray(w, float).reshape(len(t), 6)
    if len(t) < 2:
        return np.zeros(N_FEATURES)
    off = (t >= OFFSET[0]) & (t <= OFFSET[1])
    w0 = w - (w[off].mean(0) if off.any() else w[0])
    tc = contact_time(t, w)
    n = max(int(np.searchsorted(t, tc - GAP, side="right")), 2)
    return np.r_[_bin_means(t[:n], w0[:n]).ravel(), tc]


def pattern_or_empty(t, w) -> list[float]:
    """:func:`signal_features` as a list, or ``[]`` (no characterisation) with < 2 samples."""
    return signal_features(t, w).tolist() if len(t) >= 2 else []
