"""Figures of the anytime evaluation: the alarm trade-off curve and example trials."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rcbht_monitor.viz import new_figure


def plot_alarm_curve(metrics: dict, path: Path) -> None:
    doms = [(d, r) for d, r in metrics["domains"].items() if "curve" in r]
    fig = new_figure(5.2 * max(1, len(doms)), 4.2)
    for j, (dom, res) in enumerate(doms):
        ax = fig.add_subplot(1, len(doms), j + 1)
        for key, lab in (("median_delay_start", "from trial start"),
                         ("median_delay_contact", "from first contact")):
            pts = [(c[key], c["false_alarm_rate"], c["threshold"]) for c in res["curve"]
                   if c[key] is not None and c["false_alarm_rate"] is not None]
            if pts:
                x, fa, thr = zip(*pts)
                ax.plot(x, np.array(fa) * 100, "o-", ms=3, label=f"median delay {lab}")
                for xi, fi, ti in list(zip(x, fa, thr))[::3]:
                    ax.annotate(f"{ti:.6g}", (xi, fi * 100), fontsize=6, alpha=0.7)
        ax.set_xlabel("median alarm delay of failures [s] (misses count as never)")
        ax.set_ylabel("false-alarm rate on successes [%]")
        ax.set_title(f"{dom}: sweep of the threshold (per-fold models, k, contact gate)",
                     fontsize=9)
        ax.grid(alpha=0.3)
        if ax.lines:  # a sweep whose medians all land on misses draws nothing
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


def plot_examples(dom: str, res: dict, path: Path) -> None:
    ex = res["examples"]
    fig = new_figure(10, 1.9 * len(ex) + 0.6)
    for j, (tid, e) in enumerate(ex.items()):
        ax = fig.add_subplot(len(ex), 1, j + 1)
        ax.plot(e["t"], e["p"], lw=1.2, color="tab:red" if e["label"] else "tab:green")
        ax.axhline(e["threshold"], color="grey", ls="--", lw=0.8)
        if e.get("threshold_later") is not None:
            ax.axhline(e["threshold_later"], color="grey", ls=":", lw=0.8)
        for name, s in e["states"]:
            ax.axvline(s, color="tab:blue", lw=0.6, alpha=0.5)
            ax.text(s, 1.02, name[:3], fontsize=6, color="tab:blue", va="bottom")
        if e["contact"] is not None:
            ax.axvline(e["contact"], color="black", ls=":", lw=1)
        if e["alarm"] is not None:
            ax.axvline(e["alarm"], color="tab:red", lw=2)
        outcome = "failure" if e["label"] else "success"
        alarm = f"alarm at {e['alarm']:.2f} s" if e["alarm"] is not None else "no alarm"
        later = e.get("threshold_later")
        bars = f"threshold {e['threshold']:.6g}" if later is None else \
            f"after contact: first state {e['threshold']:.6g}, later {later:.6g}"
        ax.set_title(f"{tid} ({outcome}): {alarm}; {bars}, k={e['k']}", fontsize=8,
                     loc="left")
        ax.set_ylim(-0.03, 1.12)
        ax.set_ylabel("p_failure", fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    ax.set_xlabel("time from trial start [s]  (dotted: first contact; thin blue: state "
                  "starts; thick red: alarm)", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
