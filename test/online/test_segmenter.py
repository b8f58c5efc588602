"""The segmenter core's own rules, one at a time: the start-up hold, the anytime grid in a gap,
samples before the first state, flags. (Telling writers apart: test_writers.py; whole trials
against the offline verdicts: test_cores.py and the fault files.)"""

from __future__ import annotations

import pytest

import rcbht_monitor.online.segmenter as segmenter
from rcbht_monitor.online.segmenter import SegmenterCore
from rcbht_monitor.taxonomy import load_config

P = 5_000_000  # the HIRO task's period, ns


def _core(**kw) -> SegmenterCore:
    return SegmenterCore(load_config(), **kw)


def _stream(seg: SegmenterCore, n: int, t0: int = 0, step: int = P, src0: int = 10) -> list:
    out = []
    for k in range(n):
        out += seg.wrench(t0 + k * step, [0.1 * k] * 6, src0 + k, k + 1)
    return out


def test_gap_in_the_stream_costs_one_prefix():
    seg = _core(eval_period=0.1)
    seg.state("approach", 1)
    out = _stream(seg, 100)
    out += seg.wrench(100 * P + 3_600_001_000_000, [0.0] * 6, 500, 101)  # an hour later
    out += seg.end("test")
    prefixes = [m for m in out if m["kind"] == "prefix"]
    assert len(prefixes) == 5  # 4 in the first 0.5 s, one for the hour
    assert prefixes[-1]["t"] == pytest.approx(0.5)


def test_startup_hold_then_live_state_ignores_late_history(clock):
    seg = _core(startup_hold=4.0)
    assert seg.history("state", "rotation") == []  # during the hold: kept
    seg.state("approach", 1)  # live: the hold ends (the history is applied first)
    assert seg.live
    assert seg.history("state", "mating") == [] and seg.stale_history == 1


def test_samples_before_the_first_state_make_no_trial():
    seg = _core(eval_period=0.0)
    seg.state("approach", 1)
    _stream(seg, 50)
    seg.state("end")  # a controller that publishes states: what follows an end is no trial
    out = _stream(seg, 50, t0=50 * P, src0=60)
    assert seg.trial is not None and not seg.trial.stated
    out += seg.set_trial_name("next", 200) + seg.state("approach", 201) + \
        _stream(seg, 10, t0=110 * P, src0=300)
    assert seg.trial.trial == "next" and seg.trial.stated
    assert not [m for m in out if m["kind"] == "checkpoint"]


def test_unstated_fragment_passes_its_announced_name_on():
    seg = _core(eval_period=0.0)
    seg.set_trial_name("announced", 1)
    _stream(seg, 50)
    seg.state("approach", 100)
    _stream(seg, 10, t0=60 * P, src0=200)
    assert seg.trial.trial == "announced" and seg.unstated_dropped == 1


def test_flags_render_once_per_kind_and_value():
    seg = _core(eval_period=0.0)
    seg.state("approach", 1)
    _stream(seg, 20)
    for _ in range(300):
        seg.state("approach")
        seg.state("wobble")
    cp = seg.end("test")[-1]
    assert "repeated-state:approach (x300)" in cp["flags"]
    assert "unknown-state:wobble (x300)" in cp["flags"]
    assert len(cp["flags"]) < 10


def test_sparse_samples_flag_needs_a_share_of_skipped_periods():
    seg = _core(eval_period=0.0)
    seg.state("approach", 1)
    _stream(seg, 200, step=2 * P)  # every step skips a period
    cp = seg.end("test")[-1]
    assert any(f.startswith("sparse-samples:199 of 200") for f in cp["flags"])
    dense = _core(eval_period=0.0)
    dense.state("approach", 1)
    _stream(dense, 200)
    assert not any(f.startswith("sparse-samples") for f in dense.end("test")[-1]["flags"])
    assert segmenter.SPARSE_MIN >= 2
