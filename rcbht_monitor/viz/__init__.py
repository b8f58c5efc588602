"""Every matplotlib figure. May import ``taxonomy``, ``features`` and ``learn``.
"""

from __future__ import annotations

from typing import Any


def new_figure(width: float, height: float, dpi: int = 110) -> Any:
    """A matplotlib Figure on the Agg canvas (no pyplot, no display; matplotlib is imported
    only when a figure is drawn)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig
