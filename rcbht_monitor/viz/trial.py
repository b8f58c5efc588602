"""The thesis Fig. A.5 view of a trial: signal, primitives, MC/LLB labels, states by name,
and the monitor's verdicts (a model bundle's outcome and p_failure per state, the end
verdict, the anytime alarm's time).

One panel per axis (Fx..Mz) on a shared time axis. Drawn on a bare
:class:`matplotlib.figure.Figure` rendered by Agg, so no pyplot state is touched.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from rcbht_monitor.io.trials import Trial
from rcbht_monitor.taxonomy import Encoding, encode
from rcbht_monitor.taxonomy.primitives import Primitive

if TYPE_CHECKING:
    from rcbht_monitor.learn.bundle import ModelBundle
    from rcbht_monitor.taxonomy.config import TaxonomyConfig

FIGSIZE = (16.0, 14.0)
DPI = 110
LABEL_FONT = 7.0  # pt, MC and LLB labels
STATE_FONT = 9.0
UNITS = {"Fx": "N", "Fy": "N", "Fz": "N", "Mx": "N·m", "My": "N·m", "Mz": "N·m"}
GRAD_COLORS = {
    "pimp": "#d100d1", "bpos": "#8b0000", "mpos": "#e0301e", "spos": "#f4a582",
    "cons": "#1a9850",
    "sneg": "#92c5de", "mneg": "#2166ac", "bneg": "#08306b", "nimp": "#00b3b3",
    "none": "#000000", "": "#000000",
}
BAND_COLORS = ("#e8eef8", "#fbf3e0")
LLB_COLORS = ("#b2182b", "#f08a8a")  # alternating span bars, so neighbours stay apart
SUCCESS, FAILURE, UNCERTAIN = "#1a7f37", "#cf222e", "#b35900"
MARKS = {"success": ("✓", SUCCESS), "failure": ("✗", FAILURE), "uncertain": ("?", UNCERTAIN)}
ALARM = "#d4001a"
MC_NAMES = {"a": "adjustment", "i": "increase", "d": "decrease", "k": "constant",
            "pc": "positive contact", "nc": "negative contact", "c": "contact"}
LLB_NAMES = {"FX": "fixed", "CT": "contact", "PS": "push", "PL": "pull", "AL": "align",
             "SH": "shift", "N": "noise"}
# signal occupies this fraction of a panel's height; text rows sit above / below it
SIGNAL_BAND = (0.27, 0.76)
MC_ROWS = (0.80, 0.87, 0.94)
LLB_ROWS = (0.04, 0.12)
LLB_BAR = 0.21
STATE_ROWS = (1.03, 1.13)


@dataclass
class _Shown:
    """How many labels of a kind were drawn out of how many exist."""

    shown: int = 0
    total: int = 0

    def add(self, other: _Shown) -> None:
        self.shown += other.shown
        self.total += other.total

    @property
    def hidden(self) -> int:
        return self.total - self.shown


class _Rows:
    """Greedy placement of labels on a few text rows: a label goes on the first free row."""

    def __init__(self, n_rows: int, px_per_s: float, span: tuple[float, float],
                 pad_px: float = 3.0) -> None:
        self.right = [-np.inf] * n_rows
        self.px_per_s = px_per_s
        self.span = span
        self.pad = pad_px

    def place(self, t: float, width_px: float) -> tuple[int | None, float]:
        """Row for a label centred at ``t`` (None: it overlaps on every row) and its centre.

        The centre is pulled inside the time axis so that no label is cut at an edge.
        """
        half = width_px / 2 / self.px_per_s
        lo, hi = self.span
        t = min(max(t, lo + half), hi - half) if hi - lo > 2 * half else (lo + hi) / 2
        x = t * self.px_per_s
        for row, edge in enumerate(self.right):
            if x - width_px / 2 >= edge + self.pad:
                self.right[row] = x + width_px / 2
                return row, t
        return None, t


def plot_trial(trial: Trial, output: str | Path, profile: str | None = None,
               encoding: Encoding | None = None, bundle: ModelBundle | None = None,
               config: TaxonomyConfig | None = None, note: str = "") -> Path:
    """Draw :func:`trial_figure` into the PNG ``output`` (its folder is created); returns
    its path."""
    out = Path(output)
    out.parent.mkdir(parents=True, exist_ok=True)
    trial_figure(trial, profile, encoding, bundle, config, note).savefig(out, dpi=DPI)
    return out


def trial_figure(trial: Trial, profile: str | None = None, encoding: Encoding | None = None,
                 bundle: ModelBundle | None = None, config: TaxonomyConfig | None = None,
                 note: str = "") -> Figure:
    """The Fig. A.5 view of ``trial`` as a Figure on an Agg canvas.

    Args:
        profile: the taxonomy profile of the drawn layers (None: the default, ``online``).
        encoding: draw this encoding (e.g. a prefix snapshot) instead of encoding the trial.
        bundle: a model bundle whose verdicts to show: outcome and p_failure per state, the
            end verdict, and the anytime alarm's time (a dashed line) if one fires; only
            those that fall inside ``encoding``. None: state names only.
        config: the taxonomy configuration (task and profile) the layers are encoded with
            (None: that of ``profile`` in the default task).
        note: a line for the title, e.g. why no verdicts are shown.
    """
    enc = encoding or encode(trial.t, trial.wrench, trial.states(), config=config,
                             profile=None if config else profile)
    verdicts = _shown_verdicts(bundle.predict_trial(trial), trial, enc) if bundle else None
    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(enc.axes), 1, sharex=True)
    fig.subplots_adjust(left=0.06, right=0.972, top=0.89, bottom=0.1, hspace=0.12)
    t = np.asarray(trial.t, dtype=float)
    span = (float(t[0]), float(t[-1]))
    px_per_s = _px_per_second(fig, axes[0], *span)
    mc_count, llb_count = _Shown(), _Shown()
    for a, (name, ax) in enumerate(zip(enc.axes, axes)):
        layers = enc.axes[name]
        _draw_bands(ax, enc)
        _draw_signal(ax, t, np.asarray(trial.wrench, dtype=float)[:, a], layers.segments)
        mcs = _draw_labels(ax, [(m.t_avg, m.label) for m in layers.composites], MC_ROWS,
                           "black", _Rows(len(MC_ROWS), px_per_s, span))
        _draw_llb_bars(ax, [b.span for b in layers.behaviors])
        llbs = _draw_labels(ax, [(b.t_avg, b.label) for b in layers.behaviors], LLB_ROWS,
                            LLB_COLORS[0], _Rows(len(LLB_ROWS), px_per_s, span), weight="bold")
        _style_panel(ax, name, layers.thresholds, mcs, llbs)
        mc_count.add(mcs)
        llb_count.add(llbs)
    axes[0].set_xlim(*span)
    axes[-1].set_xlabel("time [s]")
    placer = _Rows(len(STATE_ROWS), px_per_s, span, pad_px=6.0)
    _draw_state_names(axes[0], enc, verdicts, placer)
    if verdicts and "alarm" in verdicts:
        _draw_alarm(axes, span[0] + verdicts["alarm"]["t"], placer)
    _title(fig, trial, enc, mc_count, llb_count, bundle, verdicts, note)
    _legend(fig, verdicts is not None)
    return fig


def _shown_verdicts(records: Sequence[dict[str, Any]], trial: Trial, enc: Encoding
                    ) -> dict[str, dict[str, Any]]:
    """The bundle's verdicts by checkpoint (``alarm`` for the anytime alarm), keeping only
    those decided inside ``enc`` (all of them when it covers the whole trial)."""
    by_name = {v["checkpoint"]: v for v in records}
    if enc.t_end >= trial.t_end:
        return by_name
    ends = {name: hi for name, _, hi in enc.intervals()}
    out = {k: v for k, v in by_name.items() if k in ends and ends[k] <= enc.t_end}
    alarm = by_name.get("alarm")
    if alarm is not None and float(trial.t[0]) + alarm["t"] <= enc.t_end:
        out["alarm"] = alarm
    return out


# ----------------------------------------------------------------------------- geometry

def _px_per_second(fig: Figure, ax: Axes, t0: float, t1: float) -> float:
    width_px = ax.get_position().width * fig.get_figwidth() * fig.dpi
    return width_px / max(t1 - t0, 1e-9)


def _text_px(text: str, fontsize: float, dpi: float = DPI) -> float:
    """Rough rendered width of ``text`` (DejaVu Sans averages ~0.62 em per character)."""
    return 0.62 * fontsize * len(text) * dpi / 72.0


def _segment_lines(segs: Sequence[Primitive]) -> np.ndarray:
    """``(n, 2, 2)`` line ends: min -> max for a rising segment, max -> min for a falling one."""
    out = np.empty((len(segs), 2, 2))
    for i, p in enumerate(segs):
        y0, y1 = (p.min, p.max) if p.gradient >= 0 else (p.max, p.min)
        out[i] = ((p.t_start, y0), (p.t_end, y1))
    return out


def _ylim(y: np.ndarray, segs: Sequence[Primitive]) -> tuple[float, float]:
    """Limits that put the signal in ``SIGNAL_BAND`` and leave room for the text rows."""
    lo, hi = float(np.min(y)), float(np.max(y))
    if segs:
        lo = min(lo, min(p.min for p in segs))
        hi = max(hi, max(p.max for p in segs))
    span = hi - lo if hi > lo else max(abs(hi), 1.0) * 0.1
    b0, b1 = SIGNAL_BAND
    scale = span / (b1 - b0)
    return lo - b0 * scale, hi + (1.0 - b1) * scale


# ------------------------------------------------------------------------------ drawing

def _clipped_intervals(enc: Encoding) -> list[tuple[int, str, float, float]]:
    """``(k, state, start, end)`` of the state intervals that lie inside the encoded data."""
    out = []
    for k, (name, lo, hi) in enumerate(enc.intervals()):
        lo_c, hi_c = max(lo, enc.t_start), min(hi, enc.t_end)
        if lo <= enc.t_end and lo_c <= hi_c:
            out.append((k, name, lo_c, hi_c))
    return out


def _draw_bands(ax: Axes, enc: Encoding) -> None:
    for j, (_, _, lo, hi) in enumerate(_clipped_intervals(enc)):
        ax.axvspan(lo, hi, color=BAND_COLORS[j % 2], zorder=0, lw=0)
        ax.axvline(lo, color="#7b8794", lw=0.8, zorder=0.5)


def _draw_signal(ax: Axes, t: np.ndarray, y: np.ndarray, segs: Sequence[Primitive]) -> None:
    ax.plot(t, y, color="#8c8c8c", lw=0.6, zorder=1)
    colors = [GRAD_COLORS.get(p.label, "black") for p in segs]
    ax.add_collection(LineCollection(_segment_lines(segs), colors=colors, linewidths=1.3,
                                     zorder=2))
    ax.set_ylim(*_ylim(y, segs))


def _draw_labels(ax: Axes, items: Sequence[tuple[float, str]], rows: Sequence[float],
                 color: str, placer: _Rows, weight: str = "normal") -> _Shown:
    """Write labels at their times on the first row where they overlap nothing; count them."""
    trans = ax.get_xaxis_transform()
    shown = 0
    for t, label in sorted(items):
        row, x = placer.place(t, _text_px(label, LABEL_FONT))
        if row is None:
            continue
        ax.text(x, rows[row], label, transform=trans, ha="center", va="center", color=color,
                fontsize=LABEL_FONT, fontweight=weight, clip_on=True, zorder=4)
        shown += 1
    return _Shown(shown, len(items))


def _draw_llb_bars(ax: Axes, spans: Sequence[tuple[float, float]]) -> None:
    trans = ax.get_xaxis_transform()
    for i, (lo, hi) in enumerate(spans):
        ax.plot([lo, hi], [LLB_BAR, LLB_BAR], transform=trans, color=LLB_COLORS[i % 2], lw=2.2,
                solid_capstyle="butt", zorder=3)


def _style_panel(ax: Axes, name: str, thresholds: Sequence[float], mcs: _Shown,
                 llbs: _Shown) -> None:
    """Axis label, a light time grid, and the thresholds and label counts in the margin."""
    unit = UNITS.get(name, "?")
    ax.set_ylabel(f"{name} [{unit}]", fontsize=11)
    ax.grid(True, axis="x", color="#c8c8c8", lw=0.4, ls=":")
    thr = "/".join(f"{v:.3g}" for v in thresholds)
    lines = [f"thr {thr} {unit}/s", f"MC {mcs.shown}/{mcs.total}  LLB {llbs.shown}/{llbs.total}"]
    ax.text(1.004, 0.5, "\n".join(lines), transform=ax.transAxes, rotation=90, ha="left",
            va="center", fontsize=6.5, color="#555555", linespacing=1.3)


def _outcome(v: dict[str, Any]) -> str:
    """A verdict's outcome (success, failure, uncertain; a record without one: its verdict)."""
    return v.get("outcome") or v["verdict"]


def _verdict_mark(v: dict[str, Any] | None) -> tuple[str, str]:
    """`` ✓ success p=0.012`` / `` ✗ failure p=0.987`` / `` ? uncertain p=0.640`` and its
    colour; ``("", "black")`` without a verdict."""
    if v is None:
        return "", "black"
    outcome = _outcome(v)
    mark, color = MARKS.get(outcome, ("", "black"))
    return f" {mark} {outcome} p={v['p_failure']:.3f}", color


def _draw_state_names(ax: Axes, enc: Encoding, verdicts: dict[str, dict] | None,
                      placer: _Rows) -> None:
    """State names with the verdict at their end above the first panel (two rows if
    crowded)."""
    trans = ax.get_xaxis_transform()
    for _, name, lo, hi in _clipped_intervals(enc):
        mark, color = _verdict_mark((verdicts or {}).get(name))
        text = name + mark
        row, x = placer.place((lo + hi) / 2, _text_px(text, STATE_FONT) + 8)
        ax.text(x, STATE_ROWS[row or 0], text, transform=trans, ha="center", va="bottom",
                fontsize=STATE_FONT, fontweight="bold", color=color, clip_on=False,
                bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": color, "lw": 0.6})


def _draw_alarm(axes: Sequence[Axes], t: float, placer: _Rows) -> None:
    """A dashed line at the anytime alarm through every panel, labelled above the first
    (where the state names leave room)."""
    for ax in axes:
        ax.axvline(t, color=ALARM, lw=1.4, ls="--", zorder=3)
    text = f"alarm {t:.2f} s"
    row, _ = placer.place(t, _text_px(text, STATE_FONT) + 8)
    if row is not None:
        axes[0].text(t, STATE_ROWS[row], text, transform=axes[0].get_xaxis_transform(),
                     ha="center", va="bottom", fontsize=STATE_FONT, color="white",
                     fontweight="bold", clip_on=False,
                     bbox={"boxstyle": "round,pad=0.2", "fc": ALARM, "ec": ALARM, "lw": 0.6})


# ------------------------------------------------------------------------- title, legend

def _unreached(enc: Encoding) -> list[str]:
    """States whose start lies after the encoded data (no band is drawn for them)."""
    inside = {k for k, *_ in _clipped_intervals(enc)}
    return [f"{name} (starts {lo:g} s)" for k, (name, lo, _) in enumerate(enc.intervals())
            if k not in inside]


def _monitor_line(bundle: ModelBundle, verdicts: dict[str, dict]) -> str:
    """What the model says about the whole trial: its end verdict and the anytime alarm."""
    path = getattr(bundle, "path", None)
    sha = (getattr(bundle, "file_sha256", None) or "")[:12]
    parts = [f"monitor: {Path(path).name if path else 'model'}"
             f"{f' (sha256 {sha})' if sha else ''}, profile {bundle.profile}"]
    end = verdicts.get("end")
    if end is not None:
        parts.append(f"end verdict {_outcome(end)} (p_failure {end['p_failure']:.3f})")
    alarm = verdicts.get("alarm")
    parts.append(f"anytime alarm at t = {alarm['t']:.2f} s (p_failure "
                 f"{alarm['p_failure']:.3f})" if alarm else "no anytime alarm")
    return "    |    ".join(parts)


def _title(fig: Figure, trial: Trial, enc: Encoding, mcs: _Shown, llbs: _Shown,
           bundle: ModelBundle | None, verdicts: dict[str, dict] | None, note: str = "") -> None:
    head = (f"{trial.id}    label: {trial.outcome or 'none'}    profile: {enc.profile}"
            f"    {enc.n_samples} samples, {enc.t_end - enc.t_start:.2f} s")
    notes = []
    if mcs.hidden or llbs.hidden:
        notes.append(f"labels thinned to avoid overlap: {mcs.shown}/{mcs.total} MC and "
                     f"{llbs.shown}/{llbs.total} LLB labels shown")
    else:
        notes.append(f"all {mcs.total} MC and {llbs.total} LLB labels shown")
    unreached = _unreached(enc)
    if unreached:
        notes.append("not reached in the data: " + ", ".join(unreached))
    if not enc.finished or enc.t_end < trial.t_end:
        notes.append(f"encoding snapshot up to {enc.t_end:g} s")
    if note:
        notes.append(note)
    fig.suptitle(head, fontsize=13, fontweight="bold", y=0.985)
    y = 0.958
    if bundle is not None and verdicts is not None:
        end = verdicts.get("end")
        color = FAILURE if (end and _outcome(end) == "failure") or "alarm" in verdicts \
            else MARKS[_outcome(end)][1] if end and _outcome(end) in MARKS else "#333333"
        fig.text(0.5, y, _monitor_line(bundle, verdicts), ha="center", va="center",
                 fontsize=10, fontweight="bold", color=color)
        y -= 0.02
    fig.text(0.5, y, "    |    ".join(notes), ha="center", va="center", fontsize=9.5,
             color="#333333")


def _abbreviations(names: dict[str, str]) -> str:
    return "   ".join(f"{k} {v}" for k, v in names.items())


def _legend(fig: Figure, with_verdicts: bool) -> None:
    """Line, colour and mark keys, then what the MC and LLB abbreviations stand for."""
    handles = [Line2D([], [], color="#8c8c8c", lw=0.8, label="raw signal")]
    handles += [Line2D([], [], color=c, lw=2, label=f"primitive {g}")
                for g, c in GRAD_COLORS.items() if g not in ("", "none")]
    handles += [
        Line2D([], [], ls="", marker="$a$", color="black", label="MC label (above)"),
        Line2D([], [], color=LLB_COLORS[0], lw=2.2, label="LLB span + label (below)"),
    ]
    state = Patch(fc=BAND_COLORS[0], ec="#9aa5b1", label="state interval")
    if with_verdicts:  # ncol=9 fills by column: two rows
        handles += [
            Line2D([], [], ls="", marker="$✓$", color=SUCCESS,
                   label="success verdict at the state's end"),
            Line2D([], [], ls="", marker="$✗$", color=FAILURE,
                   label="failure verdict (p = p_failure)"),
            Line2D([], [], ls="", marker="$?$", color=UNCERTAIN,
                   label="uncertain verdict (check it)"),
            state, Line2D([], [], color=ALARM, lw=1.4, ls="--", label="anytime alarm"),
        ]
    else:
        handles.append(state)
    fig.legend(handles=handles, loc="lower center", ncol=9, fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, 0.027))
    fig.text(0.5, 0.021, "MC labels:   " + _abbreviations(MC_NAMES), ha="center",
             va="center", fontsize=8.5)
    fig.text(0.5, 0.007, "LLB labels:   " + _abbreviations(LLB_NAMES), ha="center",
             va="center", fontsize=8.5, color=LLB_COLORS[0], fontweight="bold")
