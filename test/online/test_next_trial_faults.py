"""Faults that must cost the *next* trial nothing (docs/reliability.md): stamp jumps, flag
floods, a restart during a storm of states, re-issued summaries, sparse samples. ROS-free:
the cores wired as the nodes are (helpers/chain.py); every message through the receiving
node's checks."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rcbht_monitor.features.stream import grid_prefixes
from rcbht_monitor.io.trials import Trial, load_trial
from rcbht_monitor.online.composer import ComposerCore
from rcbht_monitor.online.messages import MAX_SENT, Flags
from rcbht_monitor.online.monitor import REISSUED, MonitorCore
from rcbht_monitor.online.segmenter import SegmenterCore
from rcbht_monitor.online.validation import (
    Runs,
    prefix_message,
    segmenter_message,
    summary_message,
)

from helpers.chain import SIM_F, SIM_S, Chain, deliver, offline, publish

HOUR_NS = 3_600_000_000_000


def _jumped(trial: Trial, at: int, jump_ns: int, offset_ns: int = 0) -> list[tuple]:
    """The trial's publications with every stamp from sample ``at`` on ``jump_ns`` later."""
    out = []
    for ev in publish(trial, offset_ns=offset_ns):
        if ev[0] == "wrench" and ev[4] > at:
            ev = (ev[0], ev[1] + jump_ns, *ev[2:])
        out.append(ev)
    return out


@pytest.mark.parametrize("jump_ns", [60_000_000_000, HOUR_NS, 24 * HOUR_NS])
def test_forward_stamp_jump_costs_one_evaluation(data_dir, bundle, jump_ns):
    """A forward jump of the stamps (clock step, driver restart) inside a trial: one anytime
    evaluation for the whole gap, at the grid times the offline rule gives; the next trial
    is exact."""
    trial, nxt = load_trial(data_dir / SIM_S), load_trial(data_dir / SIM_F)
    chain = Chain(bundle)
    prefixes: list[float] = []
    route = chain.route

    def counting(msgs):
        prefixes.extend(m["t"] for m in msgs if m["kind"] == "prefix" and m["trial"] == trial.id)
        return route(msgs)

    chain.route = counting
    deliver(chain, _jumped(trial, 1000, jump_ns))
    t = trial.t - trial.t[0]
    t = np.where(np.arange(len(t)) >= 1000, t + jump_ns / 1e9, t)
    want, _ = grid_prefixes(t)
    assert len(prefixes) == len(want) <= len(grid_prefixes(trial.t)[0]) + 1
    assert np.allclose(prefixes, want, rtol=0, atol=1e-6)
    deliver(chain, publish(nxt))
    assert chain.keys(nxt.id) == offline(bundle, nxt)
    assert all(v["complete"] for v in chain.verdicts if v["trial"] == nxt.id)


def test_backward_stamp_jump_costs_the_next_trial_nothing(data_dir, bundle):
    """Stamps an hour back inside a trial: its later samples are rejected (flagged); the next
    trial, with stamps of the stepped clock, is exact."""
    trial, nxt = load_trial(data_dir / SIM_S), load_trial(data_dir / SIM_F)
    chain = Chain(bundle)
    deliver(chain, _jumped(trial, 1000, -HOUR_NS, offset_ns=48 * HOUR_NS))
    assert all(any(f.startswith("sample-rejected") for f in v["flags"])
               for v in chain.verdicts[1:])
    deliver(chain, publish(nxt, offset_ns=47 * HOUR_NS))
    assert chain.keys(nxt.id) == offline(bundle, nxt)


def _checked(seg_out: list[dict], comp: ComposerCore, mon: MonitorCore) -> int:
    """Every segmenter message through the composer's checks, every composer message through
    the monitor's (as on the wire); returns the most flags one message carried."""
    most = 0
    for m in seg_out:
        m = segmenter_message(json.dumps(m))
        most = max(most, len(m.get("flags", [])))
        if m["kind"] == "trial_start":
            comp.runs.announce(m)
            mon.announce(m)
        elif m["kind"] == "checkpoint":
            s = summary_message(json.dumps(comp.checkpoint(m)))
            most = max(most, len(s["flags"]))
            mon.summary(s)
        elif m["kind"] == "prefix":
            p = prefix_message(json.dumps(comp.prefix(m)))
            most = max(most, len(p["flags"]))
            mon.prefix(p)
        else:
            comp.primitive(m)
    return most


_EVENT = st.one_of(
    st.tuples(st.just("repeat"), st.sampled_from(["approach", "rotation", "insertion"])),
    st.tuples(st.just("unknown"), st.text("abcdefghij-_ ", min_size=1, max_size=64)),
    st.tuples(st.just("lose"), st.integers(1, 5)),
    st.tuples(st.just("late"), st.sampled_from(["rotation", "insertion", "mating"])),
    st.tuples(st.just("nan"), st.integers(0, 5)),
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(events=st.lists(st.tuples(st.integers(1, 2000), _EVENT), min_size=50, max_size=600))
def test_own_messages_pass_own_checks_on_flag_heavy_trials(bundle, events):
    """Hundreds of repeated, unknown and late states, loss events and rejected samples in one
    trial: every message the segmenter and the composer send passes the next node's checks,
    each with at most MAX_SENT flags plus the composer's own."""
    seg = SegmenterCore(bundle.config, reorder=4, eval_period=0.5)
    comp, mon = ComposerCore(bundle.config, runs=Runs()), MonitorCore(bundle, Runs())
    at: dict[int, list[tuple]] = {}
    for k, ev in events:
        at.setdefault(k, []).append(ev)
    out = seg.set_trial_name("flood") + seg.state("approach", 1)
    seq, src = 0, 2
    for k in range(2000):
        for kind, arg in at.get(k, []):
            if kind in ("repeat", "unknown"):
                out += seg.state(str(arg), src)
            elif kind == "late":
                out += seg.state(str(arg), 1 + src // 2)  # published long before: late
            elif kind == "lose":
                seq += int(arg)
            src += 1
        row = [float(np.sin(k / 50.0))] * 6
        if any(kind == "nan" for kind, _ in at.get(k, [])):
            row[0] = float("nan")
        seq += 1
        out += seg.wrench(k * 5_000_000, row, src, seq)
        src += 1
    out += seg.state("end")
    assert _checked(out, comp, mon) <= MAX_SENT + 4


def test_a_ten_minute_flag_flood_keeps_its_alarm(data_dir, bundle):
    """A failure trial padded to 10 minutes of idle stream with a repeated state every 50
    samples and a loss event every 100: its messages pass every check, its flags stay a few,
    and the next trial is exact."""
    trial, nxt = load_trial(data_dir / SIM_F), load_trial(data_dir / SIM_S)
    seg = SegmenterCore(bundle.config, reorder=4, eval_period=1.0)
    comp, mon = ComposerCore(bundle.config, runs=Runs()), MonitorCore(bundle, Runs())
    events = publish(trial, end=False)
    last = events[-1]
    n, t0 = 120_000, last[1]
    most = _checked(sum((_feed(seg, ev) for ev in events), []), comp, mon)
    out: list[dict] = []
    for k in range(1, n - len(trial.t)):
        if k % 50 == 0:
            out += seg.state("mating", last[3] + 2 * k)
        seq = last[4] + k + (k // 100)  # a sample lost every 100
        out += seg.wrench(t0 + k * 5_000_000, list(last[2]), last[3] + 2 * k + 1, seq)
        if len(out) > 2000:
            most = max(most, _checked(out, comp, mon))
            out = []
    out += seg.state("end")
    most = max(most, _checked(out, comp, mon))
    assert most <= 8
    assert mon.alarm  # the failure's alarm survived the flood
    chain = Chain(bundle)
    deliver(chain, publish(nxt))
    assert chain.keys() == offline(bundle, nxt)


def _feed(seg: SegmenterCore, ev: tuple) -> list[dict]:
    if ev[0] == "trial":
        return seg.set_trial_name(ev[1], ev[2])
    if ev[0] == "state":
        return seg.state(ev[1], ev[2])
    return seg.wrench(ev[1], ev[2], ev[3], ev[4])


def test_flags_aggregate_per_kind():
    flags = Flags()
    for _ in range(500):
        flags.add("repeated-state", "approach")
        flags.count("samples-lost", 3)
    for k in range(100):
        flags.add("unknown-state", f"s{k}")
    out = flags.render()
    assert out[:2] == ["repeated-state:approach (x500)", "samples-lost:1500"]
    assert out[-1] == "unknown-state:+92 more" and len(out) == 11


def test_history_after_the_startup_hold_is_ignored(data_dir, bundle, clock):
    """A segmenter restarted during a storm of state messages: a live state ends the hold,
    then latched history (older states and trial names) arrives late. It is ignored: the
    trial that starts after the restart is normal (no `joined-mid-trial`) and exact."""
    trial = load_trial(data_dir / SIM_S)
    chain = Chain(bundle)
    chain.seg = SegmenterCore(bundle.config, 20, startup_hold=4.0)
    chain.state("approach", 1)  # live: the hold ends
    chain.state("end", 2)
    for name in ("rotation", "insertion", "mating"):
        chain.route(chain.seg.history("state", name))
        chain.route(chain.seg.history("trial", "storm-trial"))
    clock.advance(1.0)
    chain.tick(5.0)
    deliver(chain, publish(trial))
    assert chain.seg.stale_history == 6
    assert chain.keys(trial.id) == offline(bundle, trial)
    assert all(v["complete"] and not v["flags"] for v in chain.verdicts if v["trial"] == trial.id)


def test_reissued_summaries_are_flagged_and_older_runs_keep_off_the_alarm(data_dir, bundle):
    """A restarted monitor gets the latched summaries of earlier trials: each verdict is
    flagged `reissued`; only the newest run may set the alarm (a failure of an older trial
    does not latch it, not even for a moment)."""
    fail, ok = load_trial(data_dir / SIM_F), load_trial(data_dir / SIM_S)
    seg = SegmenterCore(bundle.config, eval_period=0.0)
    comp = ComposerCore(bundle.config, runs=Runs())
    starts, summaries = [], []
    for k, trial in enumerate((fail, ok)):  # one wrench writer: its numbers go on
        for m in sum((_feed(seg, ev) for ev in publish(trial, seq0=k * 10**5)), []):
            m = segmenter_message(json.dumps(m))
            if m["kind"] == "trial_start":
                starts.append(m)
                comp.runs.announce(m)
            elif m["kind"] == "checkpoint":
                summaries.append(summary_message(json.dumps(comp.checkpoint(m))))
            else:
                comp.primitive(m)
    mon = MonitorCore(bundle, Runs(), started=time.time())
    for m in starts:
        mon.announce(m)
    alarms = []
    for s in summaries:
        v = mon.summary(s)
        alarms.append(mon.alarm)
        assert v is not None and REISSUED in v["flags"], (s["checkpoint"], s["trial"])
    assert not any(alarms)  # the failure was the older run
    assert mon.trial == ok.id


def test_sparse_samples_are_flagged_and_never_alarm(data_dir, bundle):
    """A stream sparser than the task's period (every other sample: 100 Hz for 5 ms): every
    verdict says `sparse-samples` (WARN), and a failure latches no alarm."""
    trial = load_trial(data_dir / SIM_F)
    sparse = Trial(trial.name, trial.dataset, None, trial.t[::2], trial.wrench[::2],
                   trial.state_entries, trial.outcome)
    chain = Chain(bundle)
    deliver(chain, publish(sparse))
    assert chain.verdicts and all(
        not v["complete"] and any(f.startswith("sparse-samples") for f in v["flags"])
        for v in chain.verdicts)
    assert not chain.mon.alarm and not chain.alarms
