"""The reports' number rules: shares, quantiles with misses, percentages, numbers, JSON."""

from __future__ import annotations

import json
import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from rcbht_monitor.evaluation.formatting import (
    MISSING,
    NEVER,
    finite,
    jsonable,
    number,
    percent,
    quantile,
    share,
)


def test_share_of_nothing_is_none_and_rounds_only_when_asked():
    assert share(3, 0) is None and share(0, 0, 6) is None
    assert share(1, 3) == 1 / 3
    assert share(1, 3, 6) == 0.333333
    assert share(2.5, 1) == 2.5


@given(st.integers(0, 10_000), st.integers(1, 10_000))
def test_share_is_the_plain_ratio(k, n):
    assert share(k, n) == k / n
    assert share(k, n, 6) == round(k / n, 6)


def test_quantile_counts_a_miss_as_never():
    assert quantile([], 0.5) is None
    assert quantile([1.0, 2.0, 3.0], 0.5) == 2.0
    assert quantile([1.0, math.inf, math.inf], 0.5) is None  # the median lands on a miss
    assert quantile([1.0, 2.0, math.inf], 0.5) == 2.0
    # next to a miss: a finite value, not nan (inf would interpolate to nan or inf)
    assert quantile([1.0, math.inf], 0.0) == 1.0
    assert quantile(np.array([0.5, 0.25]), 1.0) == 0.5


def test_percent_and_number_texts():
    assert percent(0.1234) == "12.3 %" and percent(1.0) == "100.0 %"
    assert percent(0.0) == "0.0 %" and percent(None) == MISSING == "n/a"
    assert percent(None, "-") == "-" and percent(0.5, sign="") == "50.0"
    assert number(1.234) == "1.23" and number(1.234, " s") == "1.23 s"
    assert number(None, " s") == "n/a"  # no unit after a missing figure
    assert number(None, missing=NEVER) == "never"
    assert number(-0.5) == "-0.50"


def test_finite_and_jsonable():
    assert finite(None) is None and finite(math.inf) is None and finite(math.nan) is None
    assert finite(np.float32(0.5)) == 0.5 and type(finite(np.float64(2.0))) is float
    got = jsonable({1: (np.float64(0.5), np.int64(3), np.bool_(True)), "x": [math.inf, None],
                    "y": {"z": np.float32(math.nan)}, "s": "text", "i": 7})
    assert got == {"1": [0.5, 3, True], "x": [None, None], "y": {"z": None}, "s": "text",
                   "i": 7}
    assert [type(v) for v in got["1"]] == [float, int, bool]
    assert json.loads(json.dumps(got, allow_nan=False)) == got

