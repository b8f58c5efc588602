"""The learning-curve figure (benchmarks/learning_curve.py): per task, failures alarmed and
false alarms on held-out successes against the successes trained on, one line per count of
failures trained on."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rcbht_monitor.viz import new_figure


def plot_learning_curve(results: Mapping[str, Mapping[str, Any]], path: str | Path) -> Path:
    """One row of two panels per task (``results[title]``: ``learning_curve``'s result);
    returns the path written."""
    fig = new_figure(8.0, 3.0 * max(len(results), 1))
    for row, (title, res) in enumerate(results.items()):
        cells = list(res["cells"].values())
        failures = sorted({c["failures_asked"] for c in cells})
        for col, (key, label) in enumerate((("alarmed_share", "failures alarmed [%]"),
                                            ("false_alarm_rate", "false alarms, held-out "
                                                                 "successes [%]"))):
            ax = fig.add_subplot(len(results), 2, 2 * row + col + 1)
            for n_f in failures:
                pts = [(c["successes_mean"], c[key]) for c in cells
                       if c["failures_asked"] == n_f and c[key] is not None]
                if pts:
                    xs, ys = zip(*sorted(pts))
                    ax.plot(xs, [100 * y for y in ys], "o-", ms=3, label=f"{n_f} failures")
            if key == "false_alarm_rate":
                ax.axhline(2.0, color="grey", lw=0.8, ls="--")
            else:
                ax.axhline(90.0, color="grey", lw=0.8, ls="--")
            ax.set_xlabel("successes trained on (mean)")
            ax.set_ylabel(label, fontsize=8)
            ax.set_title(title, fontsize=9)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    return path
