"""How the reports reckon and write their figures, one rule each: a share of a count, a
quantile of times that may never have come, a share as a percentage, a number with its unit,
and metrics as JSON (report.md, anytime.md, the learning-curve and benchmark tables,
``rcbht evaluate --model``). Each report keeps its own text for a missing value
(``missing``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

MISSING = "n/a"  # a figure without a value (no trials of its kind, a median on a miss)
NEVER = "never"  # a time that never came (a median delay landing on a missed alarm)


def share(k: float, n: float, digits: int | None = None) -> float | None:
    """``k / n``, or None when ``n`` is 0.

    Args:
        k: the count (or sum) of the hits.
        n: the count they are out of.
        digits: round to this many decimals (None: unrounded).
    """
    if not n:
        return None
    return k / n if digits is None else round(k / n, digits)


def quantile(v: Sequence[float], q: float) -> float | None:
    """The ``q`` quantile of ``v``, a miss (an alarm that never came) given as +inf.

    Returns:
        The quantile; None when it lands on a miss or ``v`` is empty.
    """
    if not len(v):
        return None
    big = 1e300  # a miss, finite: inf would turn "lands exactly next to a miss" into nan
    x = float(np.quantile(np.minimum(np.asarray(v, float), big), q))
    return None if x >= big / 10 else x


def percent(v: float | None, missing: str = MISSING, sign: str = " %") -> str:
    """A share as a percentage with one decimal: ``0.1234`` -> ``"12.3 %"``.

    Args:
        v: the share (1.0 = 100 %), or None.
        missing: the text for None.
        sign: written after the figure (``""``: a table column that names the unit).
    """
    return missing if v is None else f"{100 * v:.1f}{sign}"


def number(v: float | None, unit: str = "", missing: str = MISSING) -> str:
    """A figure with two decimals and its unit: ``1.234, " s"`` -> ``"1.23 s"``.

    Args:
        v: the figure, or None.
        unit: written after the figure (not after ``missing``).
        missing: the text for None.
    """
    return missing if v is None else f"{v:.2f}{unit}"


def finite(v: float | None) -> float | None:
    """``v`` as a float, or None when it is None, infinite or NaN (JSON has no such number)."""
    return float(v) if v is not None and math.isfinite(v) else None


def jsonable(o: Any) -> Any:
    """``o`` as JSON writes it: dict keys as strings, tuples as lists, numpy scalars as Python
    numbers, infinite and NaN floats as None; anything else as it is."""
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return finite(o)
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o
