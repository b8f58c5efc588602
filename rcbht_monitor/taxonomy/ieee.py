"""IEEE-754 division and the original's similarity test (NaN falls through every comparison)."""

from __future__ import annotations

import math

INF = math.inf
NAN = math.nan


def div(a: float, b: float) -> float:
    """``a / b`` with IEEE semantics: x/0 = ±inf, 0/0 = NaN (MATLAB behaviour)."""
    if b == 0.0:
        if a == 0.0 or a != a:
            return NAN
        return math.copysign(INF, a) * math.copysign(1.0, b)
    return a / b


def zero_or_inf(x: float) -> bool:
    """True when a ratio is exactly 0 or ±inf (NaN is neither)."""
    return x == 0.0 or math.isinf(x)


def outside(x: float, low: float, high: float) -> bool:
    """True when ``x`` is 0, ±inf, above ``high`` or below ``low`` (NaN: False)."""
    return x == 0.0 or math.isinf(x) or x > high or x < low


def sim(x: float, y: float, f: float) -> bool:
    """The original's similarity: ``||x| - |y|| <= f * |max(x, y)|`` (max on signed values)."""
    return abs(abs(x) - abs(y)) <= f * abs(max(x, y))
