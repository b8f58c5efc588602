"""The slope histograms of ``rcbht calibrate``: per axis, the raw-segment |slopes| of the
calibration trials (log scale), weighted by the segments' durations when given, with the
proposed thresholds and, dashed, the source's."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from rcbht_monitor.taxonomy.calibration import Calibration
from rcbht_monitor.viz import new_figure

NAMES = ("pimp", "bpos", "mpos", "spos")
COLOURS = ("tab:red", "tab:orange", "tab:green", "tab:blue")


def plot_slopes(slopes: Mapping[str, np.ndarray], cal: Calibration, path: str | Path,
                reference: Mapping[str, Sequence[float]] | None = None,
                title: str = "", durations: Mapping[str, np.ndarray] | None = None) -> Path:
    """One panel per axis: histogram of ``|slopes|`` (log bins; with ``durations``, of the
    segments' time), ``cal``'s thresholds (solid, with the share at or above each, as
    ``cal.shares``) and ``reference``'s (dashed); a PNG."""
    axes = list(slopes)
    fig = new_figure(13, 3.2 * ((len(axes) + 2) // 3), dpi=100)
    for k, ax_name in enumerate(axes):
        ax = fig.add_subplot((len(axes) + 2) // 3, 3, k + 1)
        _panel(ax, ax_name, np.abs(np.asarray(slopes[ax_name], float)), cal,
               None if reference is None else reference.get(ax_name),
               None if durations is None else np.asarray(durations[ax_name], float))
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    return out


def _panel(ax, name: str, mag: np.ndarray, cal: Calibration,
           ref: Sequence[float] | None, dur: np.ndarray | None = None) -> None:
    thr = cal.thresholds[name]
    pos = mag[mag > 0]
    weights = None if dur is None else dur[mag > 0]
    marks = [*thr, *(ref or ())]
    lo = min(np.percentile(pos, 0.5) if len(pos) else 1e-3, min(marks) / 3)
    hi = max(pos.max() if len(pos) else 1.0, max(marks) * 3)
    bins = np.geomspace(lo, hi, 60)
    ax.hist(np.clip(pos, lo, hi), bins=bins, weights=weights, color="0.6")
    ax.set_xscale("log")
    for v, label, colour, share in zip(thr, NAMES, COLOURS, cal.shares[name]):
        ax.axvline(v, color=colour, lw=1.5, label=f"{label} {v:.3g} ({100 * share:.1f} %)")
    for v, colour in zip(ref or (), COLOURS):
        ax.axvline(v, color=colour, lw=1, ls="--")
    ax.set_title(f"{name}: {len(mag)} segments" + ("; dashed: source" if ref else ""),
                 fontsize=9)
    ax.set_xlabel("|slope| per s (raw segments)", fontsize=8)
    ax.set_ylabel("segments" if dur is None else "time (s)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6.5, loc="upper left", title="threshold (share >=)", title_fontsize=6.5)
