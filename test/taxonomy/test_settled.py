"""The settled rows (``taxonomy/settled.py``) change nothing: cleaned primitives and MC pairs
built on what is settled equal those built from scratch, whatever rows follow and whenever
the settling runs. No recorded data needed (real trials: ``test_online_core.py``)."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rcbht_monitor.taxonomy import load_config
from rcbht_monitor.taxonomy.behaviors import behaviors, pair_composites, refine_once
from rcbht_monitor.taxonomy.composites import clean_composites, cleanup_once, pair_primitives
from rcbht_monitor.taxonomy.primitives import Primitive, clean_primitives, settled_rows
from rcbht_monitor.taxonomy.settled import SettledAxis

CFG = load_config("online")


def cases(n: int) -> settings:
    return settings(max_examples=n, deadline=None, suppress_health_check=[HealthCheck.too_slow])



AMP, DUR = CFG.prim["merge_amp_ratio"], CFG.prim["merge_dur_ratio"]
THR = (1.0, 2.0, 3.0, 4.0)
# few labels, so that runs, absorptions and every pairing kind happen often
LABELS = ("bpos", "mpos", "sneg", "cons", "pimp", "nimp")
# durations and ranges far apart and alike, so both duration-pass branches fire
DURATIONS = (0.005, 0.01, 0.03, 0.2, 1.0)
RANGES = (0.0, 0.1, 0.15, 1.0, 3.0)


@st.composite
def rows(draw, n_max: int = 60) -> list[Primitive]:
    n = draw(st.integers(1, n_max))
    out, t = [], 0.0
    for _ in range(n):
        dur, rng = draw(st.sampled_from(DURATIONS)), draw(st.sampled_from(RANGES))
        low = draw(st.sampled_from((-1.0, 0.0, 0.5)))
        out.append(Primitive(low + rng / 2, low + rng, low, t, t + dur,
                             draw(st.floats(-5, 5)), draw(st.sampled_from(LABELS))))
        t += dur
    return out


def scratch(rows_: list[Primitive]):
    prims = clean_primitives([p.copy() for p in rows_], AMP, DUR)
    return prims, pair_primitives(prims, CFG.mc)


@given(rows(), st.data())
@cases(300)
def test_split_at_settled_row_cleans_the_same(rows_, data):
    """clean(rows) == clean(rows[:j]) + clean(rows[j:]) at the settled row j, for any rows
    after the ``n_final`` that are fixed."""
    n_final = data.draw(st.integers(0, len(rows_)))
    more = data.draw(rows(8))
    t = rows_[-1].t_end
    for p in more:  # continue in time after the fixed rows
        p.t_start, p.t_end = t, t + (p.t_end - p.t_start)
        t = p.t_end
    grown = rows_[:n_final] + more
    j = settled_rows(grown, n_final, AMP, DUR)
    assert 0 <= j <= max(n_final - 1, 0)
    whole = clean_primitives([p.copy() for p in grown], AMP, DUR)
    split = (clean_primitives([p.copy() for p in grown[:j]], AMP, DUR)
             + clean_primitives([p.copy() for p in grown[j:]], AMP, DUR))
    assert split == whole


@pytest.mark.slow
@given(rows(80), st.lists(st.integers(1, 10), min_size=1, max_size=12), st.data())
@cases(200)
def test_growing_rows_with_settling_equal_scratch(rows_, steps, data):
    """Rows closing a few at a time (the last one open), settled at random moments: every
    snapshot's primitives and pairs equal a rebuild from scratch."""
    keep = SettledAxis()
    n = 0
    for step in steps:
        n = min(n + step, len(rows_))
        if data.draw(st.booleans()):
            keep.advance(rows_, n - 1, THR, CFG.prim, CFG.mc)
        prims, pairs = keep.lower_layers(rows_[:n], n - 1, THR, CFG.prim, CFG.mc)
        assert (prims, pairs) == scratch(rows_[:n])
        pairs[0].zero()  # the clean-up modifies the pairs it gets: no settled one is hit
        assert keep.lower_layers(rows_[:n], n - 1, THR, CFG.prim, CFG.mc)[1] == \
            scratch(rows_[:n])[1]


def test_other_thresholds_or_a_shorter_prefix_settle_nothing():
    """Rows relabelled with other thresholds, or fewer closed rows than settled, are
    rebuilt from scratch (the settled ones are not reused)."""
    rows_ = [Primitive(0.5, 1.0, 0.0, k * 0.01, (k + 1) * 0.01, 0.0, LABELS[k % 4])
             for k in range(40)]
    keep = SettledAxis()
    keep.advance(rows_, 40, THR, CFG.prim, CFG.mc)
    assert keep.n_rows > 0 and keep.pairs
    relabelled = [Primitive(p.avg, p.max, p.min, p.t_start, p.t_end, 0.0, "cons")
                  for p in rows_]
    other = (9.0, 8.0, 7.0, 6.0)
    assert keep.lower_layers(relabelled, 40, other, CFG.prim, CFG.mc) == scratch(relabelled)
    assert keep.lower_layers(rows_[:5], 5, THR, CFG.prim, CFG.mc) == scratch(rows_[:5])


@pytest.mark.parametrize("n_final", [0, 1, 2])
def test_too_few_fixed_rows_settle_nothing(n_final):
    rows_ = [Primitive(0.5, 1.0, 0.0, k * 0.01, (k + 1) * 0.01, 0.0, "cons" if k else "bpos")
             for k in range(4)]
    assert settled_rows(rows_, n_final, AMP, DUR) == 0


def all_cycles(pairs, rotation_start):
    """Every clean-up and refinement cycle run, none skipped (the original's loops)."""
    mcs = [m.copy() for m in pairs]
    for _ in range(int(CFG.mc["cleanup_cycles"])):
        mcs = cleanup_once(mcs, rotation_start, CFG.mc)
    llbs = pair_composites(mcs, CFG.llb)
    for _ in range(int(CFG.llb["refinement_cycles"])):
        llbs = refine_once(llbs, CFG.llb)
    return mcs, llbs


@pytest.mark.slow
@given(rows(120), st.data())
@cases(400)
def test_cycles_stopped_at_a_fixed_point_give_what_every_cycle_gives(rows_, data):
    """clean_composites / behaviors stop cycling once a cycle changes nothing; the MCs and
    LLBs equal those of all cycles run (the relabelling, the contact demotion and every
    merge count as changes)."""
    _, pairs = scratch(rows_)
    t_end = rows_[-1].t_end
    rotation = data.draw(st.one_of(st.none(), st.floats(0.0, t_end)))
    want_mcs, want_llbs = all_cycles(pairs, rotation)
    mcs = clean_composites([m.copy() for m in pairs], rotation, CFG.mc)
    assert mcs == want_mcs
    assert behaviors(mcs, CFG.llb) == want_llbs
