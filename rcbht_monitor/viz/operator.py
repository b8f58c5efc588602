"""Figures of the operator-level evaluation: the latched-alarm trade-off and the calibration
of ``p_failure`` per checkpoint."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rcbht_monitor.viz import new_figure


def plot_tradeoff(curves: Mapping[str, list[dict[str, Any]]], path: Path) -> None:
    """Trial-level false alarms on successes against failures alarmed by their end, one
    line per protocol/domain, as the checkpoint threshold rises (mean over repeats)."""
    fig = new_figure(6.0, 4.4)
    ax = fig.add_subplot(1, 1, 1)
    for name, rows in curves.items():
        pts = [(r["false_alarm_rate"]["mean"], r["alarmed_share"]["mean"], r["threshold"])
               for r in rows if r["false_alarm_rate"]["mean"] is not None]
        if not pts:
            continue
        fa, al, thr = zip(*pts)
        ax.plot([100 * v for v in fa], [100 * v for v in al], "o-", ms=3, label=name)
        for f, a, t in zip(fa, al, thr):
            ax.annotate(f"{t:g}", (100 * f, 100 * a), fontsize=6, alpha=0.7)
    ax.set_xlabel("trials with a false alarm, successes [%]")
    ax.set_ylabel("failures alarmed by their end [%]")
    ax.set_title("latched alarm; label: checkpoint threshold on p_failure", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


def plot_calibration(domains: Mapping[str, Mapping[str, list[dict[str, Any]]]],
                     path: Path) -> None:
    """Reliability diagram per domain: share of failures against mean ``p_failure`` in each
    bin, one line per checkpoint (out of fold)."""
    doms = [(d, c) for d, c in domains.items() if c]
    fig = new_figure(4.6 * max(1, len(doms)), 4.2)
    for j, (dom, cal) in enumerate(doms):
        ax = fig.add_subplot(1, len(doms), j + 1)
        ax.plot([0, 1], [0, 1], "k:", lw=0.8)
        for cp, rows in cal.items():
            ax.plot([r["mean_p"] for r in rows], [r["failure_share"] for r in rows], "o-",
                    ms=3, label=f"{cp} ({sum(r['n'] for r in rows)})")
        ax.set_xlabel("mean p_failure in bin")
        ax.set_ylabel("share of failures")
        ax.set_title(f"{dom}: calibration, out of fold", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
