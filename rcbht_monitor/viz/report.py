"""Figures of the evaluation report: the thesis protocol's learning curves."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rcbht_monitor.viz import new_figure


def plot_curves(name: str, res: dict, path: Path) -> None:
    """Thesis Figs. 4.1-4.3 style: test accuracy against training-set size, PT and RT."""
    fig = new_figure(10, 4.2)
    sizes = res["sizes"]
    for k, method in enumerate(("PT", "RT")):
        ax = fig.add_subplot(1, 2, k + 1)
        c = np.array(res["curves"][method], float) * 100
        ax.fill_between(sizes, np.nanmin(c, 0), np.nanmax(c, 0), alpha=0.25, label="min-max")
        ax.plot(sizes, np.nanmean(c, 0), "o-", ms=3, label="mean")
        ax.axhline(100 * res["majority_test_accuracy"], color="grey", ls="--",
                   label="always failure")
        ax.set_title(f"{method}: {name}", fontsize=9)
        ax.set_xlabel("training trials")
        ax.set_ylabel("test accuracy [%]")
        ax.set_ylim(max(0, np.nanmin(c) - 5), 100.5)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
