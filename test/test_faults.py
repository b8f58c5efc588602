"""Fault injection: every documented fault gives a clear error, a warning plus a defined result,
or a WARN/incomplete verdict instead of a confident one; never an escaping exception or a hang.

Most cases drive the ROS-free cores (SegmenterCore -> ComposerCore -> MonitorCore, every
message through JSON as on the wire); the node faults run the console scripts as processes over
DDS (skipped without rclpy). Cases that reveal a bug are ``xfail(strict=True)`` with the
reason; the minimal reproduction is in the test.
"""

from __future__ import annotations

import gc
import io
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
import tracemalloc
import types
from collections import defaultdict
from contextlib import contextmanager, redirect_stderr
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import rcbht_monitor.online.segmenter as online
from rcbht_monitor import cli
from rcbht_monitor.features.checkpoints import EncodedTrial
from rcbht_monitor.io.bags import BagError, convert
from rcbht_monitor.io.playback import load_playback
from rcbht_monitor.io.trials import Trial, TrialFormatError, load_trial
from rcbht_monitor.learn.bundle import load_bundle
from rcbht_monitor.nodes.paths import bindir
from rcbht_monitor.online.composer import ComposerCore
from rcbht_monitor.online.messages import INCOMPLETE
from rcbht_monitor.online.monitor import MonitorCore
from rcbht_monitor.online.segmenter import SegmenterCore
from rcbht_monitor.taxonomy import load_config
from rcbht_monitor.taxonomy.encoder import MAX_ABS, STATES

from conftest import ROOT

SIM_S = "SIM_HIRO_ONE_SA_SUCCESS/20160911-2207-SideApproach-S"  # 10 s, all four states
SIM_F = "SIM_HIRO_ONE_SA_ERROR_CHARAC/XX+x0.0074"  # a failure
REAL_LONG = "REAL_HIRO_ONE_SA_SUCCESS/20121127-HIROSA-S-24"  # 73 s, idle after 11.7 s
KEYS = ("checkpoint", "verdict", "p_failure", "failure_class")
BIN = bindir()  # beside the interpreter (pip) or in a colcon install space


# ------------------------------------------------------------------------------- helpers

@pytest.fixture(scope="module")
def bundle():
    return load_bundle()


@pytest.fixture
def clock(monkeypatch):
    """A manual wall clock for the cores (``time.monotonic`` of rcbht_monitor.online.segmenter)."""

    class Clock:
        now = 1000.0

        def monotonic(self) -> float:
            return self.now

        def advance(self, dt: float) -> None:
            self.now += dt

    clk = Clock()
    monkeypatch.setattr(online, "time", _time_module(clk.monotonic))
    return clk


def _time_module(monotonic) -> types.SimpleNamespace:
    """The ``time`` module with another ``monotonic``."""
    names = {k: getattr(time, k) for k in dir(time) if not k.startswith("_")}
    return types.SimpleNamespace(**{**names, "monotonic": monotonic})


def _wire(msg: dict) -> dict:
    """What crosses a std_msgs/String topic (the nodes' to_json/from_json)."""
    return json.loads(json.dumps(msg, allow_nan=True))


def _known_bug(m: dict) -> str:
    """The checkpoints the composer cannot handle (each has its xfail test below)."""
    if m["n_samples"] < 2:
        return "tiny checkpoint"  # test_tiny_checkpoint_gives_no_confident_verdict
    if m["states"] and m["states"][0][1] > m["t_first"]:
        return "state at a rejected sample"  # test_state_recorded_at_a_rejected_sample
    return ""


class Chain:
    """The three cores wired as the nodes are (``skip_known``: checkpoints that hit a known
    bug are recorded in ``known`` instead of being routed, so a fuzz run checks the rest)."""

    def __init__(self, bundle, reorder: int = 20, seg_config=None, comp_config=None,
                 skip_known: bool = False, slim: bool = False) -> None:
        self.seg = SegmenterCore(seg_config or bundle.config, reorder)
        self.comp = ComposerCore(comp_config or bundle.config)
        self.mon = MonitorCore(bundle)
        self.skip_known = skip_known
        self.slim = slim  # keep only what the soak test checks (its memory is measured)
        self.checkpoints: list[dict] = []
        self.known: list[dict] = []
        self.emitted: list[dict] = []  # every checkpoint, in order (also those not routed)
        self.verdicts: list[dict] = []
        self.alarms: list[dict] = []  # anytime alarms
        self.updates = 0  # p_failure updates
        self.starts: list[str] = []

    def route(self, msgs: list[dict]) -> list[dict]:
        out = [_wire(m) for m in msgs]
        for m in out:
            if m["kind"] == "checkpoint":
                self.emitted.append({k: m[k] for k in ("trial", "checkpoint", "n_samples")})
                if self.skip_known and _known_bug(m):
                    self.known.append(m)  # not routed: the composer would raise
                    continue
                v = self.mon.summary(_wire(self.comp.checkpoint(m)))
                if self.slim:
                    m = {k: m[k] for k in ("trial", "checkpoint", "n_samples")}
                    v = v and {k: v[k] for k in ("trial", *KEYS, "complete", "flags")}
                self.checkpoints.append(m)
                if v is not None:
                    self.verdicts.append(v)
            elif m["kind"] == "prefix":
                update, alarm = self.mon.prefix(_wire(self.comp.prefix(m)))
                self.updates += update is not None
                if alarm is not None:
                    self.alarms.append(alarm)
            else:
                if m["kind"] == "trial_start":
                    self.starts.append(m["trial"])
                self.comp.primitive(m)
        return out

    def wrench(self, stamp_ns: int, values, src: int = 0, seq: int | None = None):
        return self.route(self.seg.wrench(stamp_ns, list(values), src, seq))

    def state(self, name: str, src: int = 0):
        return self.route(self.seg.state(name, src))

    def trial(self, name: str, src: int = 0):
        return self.route(self.seg.set_trial_name(name, src))

    def tick(self, timeout: float = 1.0):
        return self.route(self.seg.tick(timeout))

    def end(self, why: str = "test"):
        return self.route(self.seg.end(why))

    def keys(self, trial: str | None = None) -> list[tuple]:
        return [tuple(v[k] for k in KEYS) for v in self.verdicts
                if trial is None or v["trial"] == trial]


def offline(bundle, trial) -> list[tuple]:
    """``rcbht predict`` verdicts of a trial (no anytime alarm: ``Chain.alarms`` has those),
    as (checkpoint, verdict, p_failure, failure_class)."""
    return [tuple(v[k] for k in KEYS) for v in bundle.predict_trial(trial, anytime=False)]


def with_states(trial: Trial, states: list[tuple[str, float]], cfg) -> EncodedTrial:
    """The offline encoding of ``trial`` with the given reached states (not expressible as a
    state file, e.g. a skipped state)."""
    copy = Trial(trial.name, trial.dataset, trial.path, trial.t, trial.wrench,
                 trial.state_entries, trial.outcome)
    copy.reached_states = lambda: list(states)
    return EncodedTrial.of(copy, cfg)


_SOURCE = itertools.count(1)  # DDS source timestamps: increase across every publication


def publish(trial, states=None, name=True, end=True, seq0=0, offset_ns=0) -> list[tuple]:
    """The wrench_player's publications in order: trial name, each state just before its first
    sample, the samples, "end". Events carry a source timestamp (publication order); the
    final "end" carries none, so it applies at once (as in test_online_core.replay)."""
    events: list[tuple] = []
    nxt = _SOURCE.__next__

    if name:
        events.append(("trial", trial.id if hasattr(trial, "id") else trial.trial_id, nxt()))
    at: dict[int, list[str]] = defaultdict(list)
    if isinstance(trial, Trial):
        for nm, t in (trial.reached_states() if states is None else states):
            at[int(np.searchsorted(trial.t, t, side="left"))].append(nm)
    else:  # a bags.Replay
        at.update(trial.state_at)
    for k, (t, row) in enumerate(zip(trial.t, trial.wrench)):
        for nm in at.get(k, ()):
            events.append(("state", nm, nxt()))
        events.append(("wrench", round(float(t) * 1e9) + offset_ns, row.tolist(), nxt(),
                       seq0 + k + 1))
    if end:
        events.append(("state", "end", 0))
    return events


def delay_states(events: list[tuple], late: int) -> list[tuple]:
    """Every state message arrives after the ``late`` samples published after it."""
    out: list[tuple] = []
    held: list[list] = []  # [samples still to pass, event]
    for ev in events:
        if ev[0] == "trial" or (ev[0] == "state" and not ev[2]):
            out.append(ev)
            continue
        if ev[0] != "wrench":
            if late == 0:
                out.append(ev)
            else:
                held.append([late, ev])
            continue
        out.append(ev)
        for h in held:
            h[0] -= 1
        out += [h[1] for h in held if h[0] == 0]
        held = [h for h in held if h[0] > 0]
    return out + [h[1] for h in held]


def in_bursts(events: list[tuple], size: int) -> list[tuple]:
    """Samples delivered ``size`` at a time, the announcements of a burst after it."""
    out: list[tuple] = []
    burst: list[tuple] = []
    notes: list[tuple] = []
    for ev in events:
        (burst if ev[0] == "wrench" else notes).append(ev)
        if len(burst) == size:
            out += burst + notes + [("burst",)]
            burst, notes = [], []
    return out + burst + notes


def deliver(chain: Chain, events: list[tuple], source: bool = True, clock=None,
            period: float = 0.0, burst_dt: float = 0.0) -> None:
    """Feed events to the chain (``period``: wall seconds per sample); ``("burst",)``
    advances the clock by ``burst_dt`` and ticks, as the node's timer does."""
    for ev in events:
        kind = ev[0]
        if kind == "wrench":
            if clock is not None and period:
                clock.advance(period)
            chain.wrench(ev[1], ev[2], ev[3] if source else 0, ev[4])
        elif kind == "state":
            chain.state(ev[1], ev[2] if source else 0)
        elif kind == "trial":
            chain.trial(ev[1], ev[2] if source else 0)
        elif kind == "burst" and clock is not None:
            clock.advance(burst_dt)
            chain.tick(1.0)


def incomplete(flags: list[str]) -> bool:
    return any(f.startswith(INCOMPLETE) for f in flags)


# ================================================================ wrench stream faults

@pytest.mark.parametrize("axis, value", [(2, math.nan), (4, math.inf), (0, -math.inf)])
def test_nonfinite_sample_rejected_and_flagged(data_dir, bundle, axis, value):
    trial = load_trial(data_dir / SIM_S)
    bad = 1000  # in Rotation (3.77 s .. 8.34 s)
    events = publish(trial)
    k = next(i for i, ev in enumerate(events) if ev[0] == "wrench" and ev[4] == bad + 1)
    row = list(events[k][2])
    row[axis] = value
    events[k] = (*events[k][:2], row, *events[k][3:])
    chain = Chain(bundle)
    deliver(chain, events)
    want = offline(bundle, trial)
    assert [v["checkpoint"] for v in chain.verdicts] == [w[0] for w in want]
    assert chain.keys()[0] == want[0]  # Approach ended before the fault: exact
    assert chain.verdicts[0]["complete"]
    for v in chain.verdicts[1:]:
        assert not v["complete"], v
        assert any(f.startswith("sample-rejected") and "non-finite" in f for f in v["flags"])
    end = chain.checkpoints[-1]
    assert end["checkpoint"] == "end" and end["rejected"] == 1
    assert end["n_samples"] == len(trial.t) - 1  # the later samples are still encoded
    assert end["t_last"] == pytest.approx(trial.t_end - trial.t[0])


def _stamp_fault(events: list[tuple], kind: str, k: int) -> tuple[list[tuple], int]:
    """Inject a timestamp fault at sample k; returns the events and the samples rejected."""
    idx = [i for i, ev in enumerate(events) if ev[0] == "wrench"]
    i = idx[k]
    ev = events[i]
    if kind == "duplicate":  # the same stamp twice (the copy carries other values)
        dup = (ev[0], ev[1], [v + 1.0 for v in ev[2]], ev[3], ev[4])
        return events[:i + 1] + [dup] + events[i + 1:], 1
    if kind == "out-of-order":  # k+1 arrives before k: k is then older than the last
        j = idx[k + 1]
        out = list(events)
        out[i], out[j] = events[j], events[i]
        return out, 1
    if kind == "backwards-jump":  # one sample stamped 1 s in the past
        back = (ev[0], ev[1] - 1_000_000_000, ev[2], ev[3], ev[4])
        return events[:i + 1] + [back] + events[i + 1:], 1
    raise ValueError(kind)


@pytest.mark.parametrize("kind", ["duplicate", "out-of-order", "backwards-jump"])
def test_bad_stamps_rejected_and_flagged(data_dir, bundle, kind):
    trial = load_trial(data_dir / SIM_S)
    events, n_bad = _stamp_fault(publish(trial), kind, 1200)
    chain = Chain(bundle)
    deliver(chain, events, source=False)  # source stamps would reorder the swap back
    want = offline(bundle, trial)
    assert [v["checkpoint"] for v in chain.verdicts] == [w[0] for w in want]
    assert chain.keys()[0] == want[0] and chain.verdicts[0]["complete"]
    for v in chain.verdicts[1:]:
        assert not v["complete"]
        assert any(f.startswith("sample-rejected") and "does not increase" in f
                   for f in v["flags"]), v["flags"]
    end = chain.checkpoints[-1]
    n_wrench = sum(ev[0] == "wrench" for ev in events)
    assert end["rejected"] == n_bad
    assert end["n_samples"] == n_wrench - n_bad
    assert end["t_last"] == pytest.approx(trial.t_end - trial.t[0])


def test_wrench_gap_between_trials_ends_the_trial(data_dir, bundle, clock):
    """No "end" message, then a gap > wrench_timeout: the timeout gives the running state's
    and the end verdict, WARN ('interrupted': nothing says the state was over); the next
    samples start a new trial."""
    first, second = load_trial(data_dir / SIM_S), load_trial(data_dir / SIM_F)
    chain = Chain(bundle)
    deliver(chain, publish(first, end=False), clock=clock, period=0.0005)
    n = len(chain.verdicts)
    clock.advance(0.5)
    chain.tick(1.0)
    assert len(chain.verdicts) == n  # not yet
    clock.advance(0.6)
    chain.tick(1.0)
    running, end = chain.checkpoints[-2:]
    assert (running["checkpoint"], running["final"]) == ("mating", True)
    assert (end["checkpoint"], end["why"]) == ("end", "wrench timeout")
    assert chain.keys(first.id) == offline(bundle, first)
    assert all(v["complete"] for v in chain.verdicts[:-2])
    assert all(not v["complete"] and "interrupted:wrench timeout" in v["flags"]
               for v in chain.verdicts[-2:])
    deliver(chain, publish(second, name=False), clock=clock, period=0.0005)
    new = [v for v in chain.verdicts if v["trial"] != first.id]
    assert {v["trial"] for v in new} == {chain.starts[-1]} and chain.starts[-1] != first.id
    assert [tuple(v[k] for k in KEYS) for v in new] == offline(bundle, second)


def test_wrench_gap_mid_trial_splits_it(data_dir, bundle, clock):
    trial = load_trial(data_dir / SIM_S)
    events = publish(trial)
    cut = next(i for i, ev in enumerate(events) if ev[0] == "wrench" and ev[4] == 1001)
    chain = Chain(bundle)
    deliver(chain, events[:cut], clock=clock, period=0.0005)
    clock.advance(1.5)
    assert chain.tick(1.0)
    n = 1000
    prefix = Trial(trial.name, trial.dataset, None, trial.t[:n], trial.wrench[:n],
                   [e for e in trial.state_entries if e <= trial.t[n - 1]], trial.outcome)
    assert chain.keys(trial.id) == offline(bundle, prefix)  # approach, rotation, end
    assert chain.checkpoints[-1]["why"] == "wrench timeout"
    deliver(chain, events[cut:], clock=clock, period=0.0005)
    rest = [m for m in chain.checkpoints if m["trial"] != trial.id]
    assert rest and rest[0]["checkpoint"] == "approach"  # a new trial starts in Approach
    assert rest[-1]["checkpoint"] == "end" and rest[-1]["n_samples"] == len(trial.t) - n


@pytest.mark.parametrize("size, states_after", [(10, True), (200, False)])
def test_bursts_give_the_same_verdicts(data_dir, bundle, clock, size, states_after):
    """10x nominal rate, samples delivered ``size`` at a time (state messages after their
    burst, i.e. overtaken by up to ``size`` samples, or in publication order)."""
    trial = load_trial(data_dir / SIM_S)
    events = publish(trial)
    if states_after:
        events = in_bursts(events, size)
    else:
        out, n = [], 0
        for ev in events:
            out.append(ev)
            n += ev[0] == "wrench"
            if ev[0] == "wrench" and n % size == 0:
                out.append(("burst",))
        events = out
    chain = Chain(bundle)
    deliver(chain, events, clock=clock, burst_dt=size * 0.005 / 10)  # 10x the 200 Hz rate
    assert chain.keys() == offline(bundle, trial)
    assert all(v["complete"] and not v["flags"] for v in chain.verdicts)


@pytest.mark.parametrize("source", [False, True])
def test_trial_without_samples_gives_no_verdict(data_dir, bundle, clock, source):
    chain = Chain(bundle)
    chain.trial("EMPTY/no-samples", 1 if source else 0)
    for k, name in enumerate(["approach", "rotation", "insertion", "end"]):
        chain.state(name, 2 + k if source else 0)
    clock.advance(chain.seg.hold + 0.05)
    chain.tick(1.0)  # held announcements (source stamps) are applied when the stream is quiet
    clock.advance(2.0)
    chain.tick(1.0)
    assert chain.seg.trial is None and not chain.checkpoints and not chain.verdicts
    trial = load_trial(data_dir / SIM_S)  # the next trial is not disturbed
    deliver(chain, publish(trial), source=source)
    assert chain.keys() == offline(bundle, trial)
    assert {v["trial"] for v in chain.verdicts} == {trial.id}


def test_lost_samples_flagged(data_dir, bundle):
    """Publication sequence numbers with a gap (best-effort QoS dropped 3 samples)."""
    trial = load_trial(data_dir / SIM_S)
    events = [ev for ev in publish(trial) if not (ev[0] == "wrench" and 1001 <= ev[4] <= 1003)]
    chain = Chain(bundle)
    deliver(chain, events)
    assert chain.verdicts[0]["complete"]
    assert all(not v["complete"] and "samples-lost:3" in v["flags"]
               for v in chain.verdicts[1:])


# ======================================================================== controller state

def _insert_after_sample(events: list[tuple], k: int, new: list[tuple]) -> list[tuple]:
    i = next(i for i, ev in enumerate(events) if ev[0] == "wrench" and ev[4] == k + 1)
    return events[:i + 1] + new + events[i + 1:]


@pytest.mark.parametrize("name", ["wobble", "state4", "home"])
def test_unknown_state_flagged_and_ignored(data_dir, bundle, name):
    trial = load_trial(data_dir / SIM_S)
    events = _insert_after_sample(publish(trial), 1000, [("state", name, 0)])
    chain = Chain(bundle)
    deliver(chain, events, source=False)
    assert chain.keys() == offline(bundle, trial)
    assert chain.verdicts[0]["flags"] == []
    for v in chain.verdicts[1:]:
        assert f"unknown-state:{name}" in v["flags"] and v["complete"]


_REPEAT_AT = {"approach": 300, "rotation": 1000, "insertion": 1700, "mating": 1900}


@pytest.mark.parametrize("name", [
    pytest.param("approach"),
    "rotation", "insertion", "mating"])
def test_repeated_state_flagged_one_verdict_per_state(data_dir, bundle, name):
    trial = load_trial(data_dir / SIM_S)
    k = _REPEAT_AT[name]
    events = _insert_after_sample(publish(trial), k, [("state", name, 0)] * 3)
    chain = Chain(bundle)
    deliver(chain, events, source=False)
    assert chain.keys() == offline(bundle, trial)  # one verdict per state, unchanged
    assert len(chain.starts) == 1
    flagged = [v for v in chain.verdicts if f"repeated-state:{name}" in v["flags"]]
    assert flagged and flagged[-1]["checkpoint"] == "end"
    assert all(v["complete"] for v in chain.verdicts)


def test_skipped_state(data_dir, bundle):
    """approach -> insertion (no rotation, no mating): verdicts approach, insertion, end."""
    trial = load_trial(data_dir / SIM_S)
    reached = dict(trial.reached_states())
    states = [("approach", reached["approach"]), ("insertion", reached["insertion"])]
    chain = Chain(bundle)
    deliver(chain, publish(trial, states=states))
    want = offline(bundle, with_states(trial, states, bundle.config))
    assert [w[0] for w in want] == ["approach", "insertion", "end"]
    assert chain.keys() == want
    assert all(v["complete"] for v in chain.verdicts)


def test_state_before_any_wrench(data_dir, bundle, clock):
    """The trial name and "approach" arrive, the stream stays quiet for a moment, then the
    samples: the state applies to the first sample."""
    trial = load_trial(data_dir / SIM_S)
    events = publish(trial)
    chain = Chain(bundle)
    deliver(chain, events[:2])  # trial name, approach
    clock.advance(0.5)
    chain.tick(1.0)
    deliver(chain, events[2:])
    assert chain.keys() == offline(bundle, trial)
    assert {v["trial"] for v in chain.verdicts} == {trial.id}


def test_state_long_before_any_wrench_keeps_the_trial(data_dir, bundle, clock):
    trial = load_trial(data_dir / SIM_S)
    events = publish(trial)
    chain = Chain(bundle)
    deliver(chain, events[:2])  # trial name, approach
    for _ in range(100):  # 2 s of a quiet stream, the segmenter ticking every 20 ms
        clock.advance(0.02)
        chain.tick(1.0)
    deliver(chain, events[2:])
    assert chain.keys() == offline(bundle, trial)
    assert {v["trial"] for v in chain.verdicts} == {trial.id}


@pytest.mark.parametrize("first, n", [(("approach", "rotation"), None),
                                      (("rotation", "insertion"), None), ((), 1)])
def test_tiny_checkpoint_gives_no_confident_verdict(data_dir, bundle, first, n):
    trial = load_trial(data_dir / SIM_S)
    chain = Chain(bundle)
    for name in first:
        chain.state(name)
    events = publish(trial, states=[], name=False)
    if n is not None:
        events = [ev for ev in events if ev[0] == "wrench"][:n] + events[-1:]
    deliver(chain, events)
    tiny = {(m["trial"], m["checkpoint"]) for m in chain.emitted if m["n_samples"] < 2}
    assert tiny  # the fault happened
    assert all(not v["complete"] for v in chain.verdicts  # no confident verdict from < 2
               if (v["trial"], v["checkpoint"]) in tiny)
    assert chain.verdicts[-1]["checkpoint"] == "end"


@pytest.mark.parametrize("case", ["earlier-stamps", "two-states"])
def test_state_recorded_at_a_rejected_sample(bundle, case):
    chain = Chain(bundle, reorder=0)
    t0 = 10**12
    if case == "two-states":  # found by test_fuzz_chain_model (IndexError, same place)
        chain.state("approach")
        chain.state("rotation")
        chain.wrench(t0, [0.0] * 5 + [math.nan])
        chain.wrench(t0 + 5_000_000, [0.0] * 6)
    else:
        chain.wrench(t0, [0.0, 0.0, math.nan, math.nan, math.nan, math.nan])
        for k in range(20):
            chain.wrench(t0 - 10**9 + k * 5_000_000, [0.1 * k] * 6)
    chain.end("test")  # raises IndexError
    assert chain.verdicts and chain.verdicts[-1]["checkpoint"] == "end"
    assert all(not v["complete"] for v in chain.verdicts)


def test_huge_finite_samples(bundle):
    chain = Chain(bundle, reorder=0)
    for k in range(900):
        chain.wrench(10**12 + k * 5_000_000, [0.0] * 5 + [1e300 if k in (5, 600) else 0.01 * k])
    chain.end("test")
    assert [v["checkpoint"] for v in chain.verdicts] == ["approach", "end"]
    assert all(0.0 <= v["p_failure"] <= 1.0 for v in chain.verdicts)


@pytest.mark.parametrize("finish", ["end", "timeout"])
def test_wrench_without_any_state(data_dir, bundle, clock, finish):
    """No state ever: the trial starts in Approach at its first sample; approach + end."""
    trial = load_trial(data_dir / SIM_S)
    chain = Chain(bundle)
    deliver(chain, publish(trial, states=[], name=False, end=finish == "end"))
    if finish == "timeout":
        clock.advance(1.5)
        chain.tick(1.0)
    bare = Trial(trial.name, trial.dataset, None, trial.t, trial.wrench, [], trial.outcome)
    want = offline(bundle, bare)
    assert [w[0] for w in want] == ["approach", "end"]
    assert chain.keys() == want
    assert all(v["complete"] for v in chain.verdicts)


def test_startup_hold_without_history_feeds_a_fresh_trial(data_dir, bundle, clock):
    """A segmenter that starts while samples flow and no state/trial message ever comes holds
    the samples for ``startup_hold`` s (no output), then encodes them as one normal trial."""
    trial = load_trial(data_dir / SIM_S)
    chain = Chain(bundle)
    chain.seg = SegmenterCore(bundle.config, 20, startup_hold=1.0)
    events = publish(trial, states=[], name=False, end=False)
    half = len(events) // 2
    deliver(chain, events[:half])
    assert not chain.starts and not chain.checkpoints  # held, nothing encoded yet
    clock.advance(1.01)
    chain.tick(5.0)  # the hold ran out: the queued samples are encoded
    deliver(chain, events[half:])
    chain.end("done")
    bare = Trial(trial.name, trial.dataset, None, trial.t, trial.wrench, [], trial.outcome)
    assert chain.keys() == offline(bundle, bare)
    assert all(v["complete"] for v in chain.verdicts)


@pytest.mark.parametrize("reorder", [20, 5])
def test_late_state_within_reorder_is_exact(data_dir, bundle, reorder):
    trial = load_trial(data_dir / SIM_S)
    chain = Chain(bundle, reorder=reorder)
    deliver(chain, delay_states(publish(trial), reorder))
    assert chain.keys() == offline(bundle, trial)
    assert all(v["complete"] and not v["flags"] for v in chain.verdicts)


@pytest.mark.parametrize("reorder, late", [(20, 21), (20, 60), (5, 6)])
def test_late_state_beyond_reorder_is_flagged(data_dir, bundle, reorder, late):
    trial = load_trial(data_dir / SIM_S)
    events = publish(trial)
    state_src = {ev[2]: ev[1] for ev in events
                 if ev[0] == "state" and ev[2] and ev[1] != "approach"}
    chain = Chain(bundle, reorder=reorder)
    deliver(chain, delay_states(events, late))
    assert [v["checkpoint"] for v in chain.verdicts] == [w[0] for w in offline(bundle, trial)]
    for v in chain.verdicts:  # every checkpoint touched by a late state is incomplete
        assert not v["complete"]
        assert any(f.startswith("state-late") for f in v["flags"])
    late_flags = {f for v in chain.verdicts for f in v["flags"]}
    assert {f"state-late:{n}" for n in state_src.values()} <= late_flags


# ============================================================================ files, bags

def _copy_trial(src: Path, root: Path, name: str, states: str | None,
                state_file: str = "R_State.dat", crlf: bool = False) -> Path:
    folder = root / "SYN_SUCCESS" / name
    folder.mkdir(parents=True)
    data = (src / "R_Torques.dat").read_bytes()
    if crlf:
        data = data.replace(b"\r\n", b"\n").replace(b"\n", b"\r\n")
    (folder / "R_Torques.dat").write_bytes(data)
    if states is not None:
        text = states.replace("\n", "\r\n") if crlf else states
        (folder / state_file).write_bytes(text.encode())
    return folder


def _online_replay(bundle, folder: Path) -> list[tuple]:
    """The folder as the wrench_player publishes it (load_playback) through the cores."""
    chain = Chain(bundle)
    deliver(chain, publish(load_playback(folder)))
    return chain.keys()


_STATES = "0.0\n3.77\n8.34\n9.03\n"


@pytest.mark.parametrize("case, states, state_file, code, checkpoints", [
    ("missing", None, "R_State.dat", "no-state-file", ["approach", "end"]),
    ("empty", "", "R_State.dat", "empty-state-file", ["approach", "end"]),
    ("state-dat", _STATES, "State.dat", "state-dat", [*STATES, "end"]),
    ("crlf", _STATES, "R_State.dat", "state-format", [*STATES, "end"]),
    pytest.param("non-monotonic", "0.0\n8.34\n3.77\n9.03\n", "R_State.dat",
                 "state-not-monotonic", None),
])
def test_state_file_faults_warn_with_defined_result(data_dir, bundle, tmp_path, case, states,
                                                    state_file, code, checkpoints):
    src = data_dir / SIM_S
    folder = _copy_trial(src, tmp_path, case, states, state_file, crlf=case == "crlf")
    trial = load_trial(folder)
    assert code in {w.code for w in trial.warnings}
    want = offline(bundle, trial)
    if checkpoints is not None:
        assert [w[0] for w in want] == checkpoints
    if case in ("state-dat", "crlf"):  # the same trial as the original
        assert [w[1:] for w in want] == [w[1:] for w in offline(bundle, load_trial(src))]
    assert _online_replay(bundle, folder) == want


def test_both_state_files_r_state_wins(data_dir, bundle, tmp_path):
    folder = _copy_trial(data_dir / SIM_S, tmp_path, "both", _STATES)
    (folder / "State.dat").write_text("0.0\n1.0\n")
    trial = load_trial(folder)
    assert trial.state_entries == [0.0, 3.77, 8.34, 9.03]
    assert "state-dat" not in {w.code for w in trial.warnings}


@pytest.mark.parametrize("file, content, match", [
    ("State.dat", "0.0\n3.77\nrotation\n", r"State.dat:3: not a time"),
    ("R_State.dat", "0.0\n3.77 8.34\n", r"R_State.dat:2: not a time"),  # two columns
    ("R_State.dat", "0.0\r\n3.77\r\n8.34\r\nx9.03\r\n", r"R_State.dat:4: not a time"),
    ("R_Torques.dat", "t Fx Fy Fz Mx My Mz\n0 1 2 3 4 5 6\n", r"R_Torques.dat:1: non-numeric"),
    ("R_Torques.dat", "0 1 2 3 4 5 6\r\n0.005 1 2 3 4 5 6\r\n0.01 1 2 3 4 5 6 7\r\n",
     r"R_Torques.dat:3: expected 7 columns"),
    ("R_Torques.dat", "0,1,2,3,4,5,6\n", r"R_Torques.dat:1: expected 7 columns"),
])
def test_malformed_files_name_file_and_line(tmp_path, file, content, match):
    folder = tmp_path / "SYN_SUCCESS" / "bad"
    folder.mkdir(parents=True)
    (folder / "R_Torques.dat").write_text("0 1 2 3 4 5 6\n0.005 1 2 3 4 5 6\n")
    (folder / file).write_bytes(content.encode())
    with pytest.raises(TrialFormatError, match=match):
        load_trial(folder)
    with pytest.raises(TrialFormatError, match=match):
        load_playback(folder)  # the player refuses it the same way


def test_nan_state_time_is_an_error_or_warning(data_dir, tmp_path):
    folder = _copy_trial(data_dir / SIM_S, tmp_path, "nan", "0.0\nnan\n8.34\n9.03\n")
    try:
        trial = load_trial(folder)
    except TrialFormatError as exc:
        assert "R_State.dat:2" in str(exc)
        return
    assert any("nan" in w.message.lower() for w in trial.warnings), trial.warnings


def test_zero_length_first_state(data_dir, bundle, tmp_path):
    folder = _copy_trial(data_dir / SIM_S, tmp_path, "zero", "0.0\n0.0\n3.77\n")
    trial = load_trial(folder)
    assert "state-zero-length" in {w.code for w in trial.warnings}
    want = offline(bundle, trial)
    assert want[-1][0] == "end"
    assert _online_replay(bundle, folder) == want


def test_five_entry_state_file(data_dir, bundle, tmp_path):
    folder = _copy_trial(data_dir / SIM_S, tmp_path, "five", _STATES + "9.5\n")
    trial = load_trial(folder)
    assert trial.intervals()[-1][0] == "mating"
    assert offline(bundle, trial) == _online_replay(bundle, folder)


def test_folder_without_torques_player_and_cli(tmp_path, capsys):
    """load_trial/find_trials are covered in test_trials; here the player and the CLI."""
    folder = tmp_path / "SYN_SUCCESS" / "T"
    folder.mkdir(parents=True)
    (folder / "R_State.dat").write_text(_STATES)
    with pytest.raises(FileNotFoundError, match=r"SYN_SUCCESS/T: no R_Torques.dat .*R_State"):
        load_playback(folder)
    assert cli.main(["predict", str(folder)]) == 2
    assert "no trials found" in capsys.readouterr().err
    assert cli.main(["predict", str(folder.parent)]) == 2  # a dataset: the skip names the file
    assert "skipped: no R_Torques.dat (found: R_State.dat)" in capsys.readouterr().err


def test_cli_predict_reports_bad_trial_without_traceback(tmp_path):
    """A malformed trial through `rcbht predict`: exit 2 and the file:line message."""
    folder = tmp_path / "SYN_SUCCESS" / "bad"
    folder.mkdir(parents=True)
    (folder / "R_Torques.dat").write_text("0 1 2 3 4 5 6\n0.005 1 2 3 4 5\n")
    err = io.StringIO()
    with redirect_stderr(err):
        assert cli.main(["predict", str(folder)]) == 2
    assert "R_Torques.dat:2: expected 7 columns" in err.getvalue()


def test_long_idle_trial_streams_in_bounded_memory(data_dir, bundle):
    """73 s trial, idle after 11.7 s, sample by sample: the encoder's pending chunk, the
    reorder queue and the held announcements stay small, and memory grows with the closed
    primitives only, not with the samples."""
    trial = load_trial(data_dir / REAL_LONG)
    assert trial.t_end > 70 and trial.reached_states()[-1][1] < 12
    seg = SegmenterCore(bundle.config)
    events = publish(trial)
    n = sum(ev[0] == "wrench" for ev in events)
    w = bundle.config.window

    def feed(ev):
        if ev[0] == "wrench":
            seg.wrench(ev[1], ev[2], ev[3], ev[4])
        elif ev[0] == "state":
            seg.state(ev[1], ev[2])
        else:
            seg.set_trial_name(ev[1], ev[2])
        if seg.trial is not None and ev[0] == "wrench":
            assert len(seg.trial.encoder._pend_t) < w
            assert len(seg.queue) <= seg.reorder and not seg.pending

    def closed() -> int:
        return sum(seg.trial.encoder.closed_count().values())

    half = next(i for i, ev in enumerate(events) if ev[0] == "wrench" and ev[4] == n // 2)
    for ev in events[:60]:
        feed(ev)
    gc.collect()
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        c0 = closed()
        for ev in events[60:half]:
            feed(ev)
        cur1, peak1 = tracemalloc.get_traced_memory()
        c1 = closed()
        tracemalloc.reset_peak()
        for ev in events[half:-1]:
            feed(ev)
        cur2, peak2 = tracemalloc.get_traced_memory()
        c2 = closed()
    finally:
        tracemalloc.stop()
    grow1, grow2 = cur1 - base, cur2 - cur1
    assert peak2 - base <= 2 * (peak1 - base), (peak1 - base, peak2 - base)
    assert grow2 <= 2 * grow1, (grow1, grow2)
    per_sample = (grow2 - 400 * (c2 - c1)) / (n - n // 2)  # beyond ~210 B per primitive
    assert per_sample < 8, (grow2, c2 - c1, per_sample)
    assert grow1 <= 400 * (c1 - c0) + 200_000, (grow1, c1 - c0)  # (+ Approach buffers)
    end = seg.state("end")
    assert [m["checkpoint"] for m in end if m["kind"] == "checkpoint"] == ["mating", "end"]


def test_long_idle_trial_online_equals_offline(data_dir, bundle):
    trial = load_trial(data_dir / REAL_LONG)
    chain = Chain(bundle)
    deliver(chain, publish(trial))
    assert chain.keys() == offline(bundle, trial)
    assert all(v["complete"] for v in chain.verdicts)


# --- bags

def _write_bag(path: Path, topics: dict[str, str], n: int = 30, storage: str = "mcap",
               bad_sample: int | None = None) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    ty = store.types
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3

    def message(msgtype: str, k: int, topic: str):
        if msgtype == "geometry_msgs/msg/WrenchStamped":
            ns = 10**12 + k * 5_000_000
            v = math.nan if k == bad_sample else 1.0 + 0.1 * k
            vec = ty["geometry_msgs/msg/Vector3"]
            return ty[msgtype](
                header=ty["std_msgs/msg/Header"](stamp=ty["builtin_interfaces/msg/Time"](
                    sec=ns // 10**9, nanosec=ns % 10**9), frame_id="ft"),
                wrench=ty["geometry_msgs/msg/Wrench"](force=vec(x=v, y=0.0, z=0.0),
                                                      torque=vec(x=0.0, y=0.0, z=0.0)))
        if msgtype == "std_msgs/msg/String":
            text = "rotation" if topic.endswith("state") else "BAG/trial"
            return ty[msgtype](data="approach" if k == 0 and topic.endswith("state") else text)
        return ty[msgtype](data=k)  # std_msgs/msg/Int32

    with Writer(path, version=8, storage_plugin=plugin) as writer:
        conns = {t: writer.add_connection(t, m, typestore=store) for t, m in topics.items()}
        for k in range(n):
            for topic, msgtype in topics.items():
                if topic.endswith("state") and k not in (0, n // 2):
                    continue
                if topic == "/rcbht/trial" and k:
                    continue
                writer.write(conns[topic], 10**12 + k * 5_000_000,
                             store.serialize_cdr(message(msgtype, k, topic), msgtype))
    return path


_W, _S = "geometry_msgs/msg/WrenchStamped", "std_msgs/msg/String"


@pytest.mark.parametrize("topics, n, storage, match", [
    ({"/controller_state": _S}, 30, "mcap", r"no /wrench topic \(topics: /controller_state"),
    ({"/controller_state": _S}, 30, "sqlite3", r"no /wrench topic"),
    ({"/wrench": _S, "/controller_state": _S}, 30, "mcap",
     r"/wrench has type std_msgs/msg/String, expected geometry_msgs/msg/WrenchStamped"),
    ({"/wrench": _W, "/controller_state": "std_msgs/msg/Int32"}, 30, "mcap",
     r"/controller_state has type std_msgs/msg/Int32, expected std_msgs/msg/String"),
    ({"/wrench": _W, "/controller_state": _S}, 0, "mcap", r"no messages on /wrench"),
])
def test_bad_bags_raise_bag_error_naming_the_topic(tmp_path, topics, n, storage, match):
    bag = _write_bag(tmp_path / "bag", topics, n, storage)
    with pytest.raises(BagError, match=match):
        load_playback(bag)


def test_unreadable_bag(tmp_path):
    folder = tmp_path / "junk"
    folder.mkdir()
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information: [")
    with pytest.raises(BagError, match="cannot open the bag"):
        load_playback(folder)
    (tmp_path / "x.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(32))
    with pytest.raises(BagError, match="cannot open the bag"):
        load_playback(tmp_path / "x.mcap")


def test_bag_without_states_and_with_a_nan_sample(tmp_path, bundle):
    """No /controller_state: a warning and one Approach; a NaN sample in the bag is replayed
    and rejected online, so the verdicts are incomplete."""
    bag = _write_bag(tmp_path / "bag", {"/wrench": _W, "/rcbht/trial": _S}, 200, bad_sample=50)
    rp = load_playback(bag)
    assert [w.code for w in rp.warnings] == ["bag-no-states"]
    assert rp.trial_id == "BAG/trial" and rp.state_at == {} and len(rp.t) == 200
    chain = Chain(bundle)
    deliver(chain, publish(rp))
    assert [v["checkpoint"] for v in chain.verdicts] == ["approach", "end"]
    assert all(not v["complete"] for v in chain.verdicts)


def test_converted_bag_with_a_dropped_topic(data_dir, tmp_path):
    """A real converted bag rewritten without /wrench: BagError names the topic."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    src = convert(data_dir / SIM_S, tmp_path / "full")
    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([src], default_typestore=store) as reader, \
            Writer(tmp_path / "cut", version=8) as writer:
        conns = {}
        for c in reader.connections:
            if c.topic != "/wrench":
                conns[c.id] = writer.add_connection(c.topic, c.msgtype, typestore=store)
        for c, ts, raw in reader.messages():
            if c.id in conns:
                writer.write(conns[c.id], ts, raw)
    with pytest.raises(BagError, match=r"no /wrench topic .*/controller_state"):
        load_playback(tmp_path / "cut")


# ============================================================================ model bundle

@pytest.mark.parametrize("seg_profile, comp_profile", [
    ("reference", "reference"),
    pytest.param("reference", "online"),
    ("online", "reference"),
])
def test_profile_mismatch_gives_no_confident_verdict(data_dir, bundle, seg_profile,
                                                     comp_profile):
    trial = load_trial(data_dir / SIM_S)
    chain = Chain(bundle, seg_config=load_config(seg_profile),
                  comp_config=load_config(comp_profile))
    deliver(chain, publish(trial))
    assert chain.verdicts
    for v in chain.verdicts:
        assert any(f.startswith("profile-mismatch") for f in v["flags"])
        assert v["verdict"] == "unknown" or not v["complete"], v
    assert not chain.mon.alarm


def _bad_bundle(tmp_path: Path, kind: str) -> Path:
    import zipfile

    src = load_bundle().path
    out = tmp_path / f"{kind}.npz"
    raw = Path(src).read_bytes()
    if kind == "truncated":
        out.write_bytes(raw[: len(raw) // 2])
    else:  # a valid bundle of other taxonomy constants
        with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w") as zout:
            for info in zin.infolist():
                data = zin.read(info)
                if info.filename == "meta.json":
                    meta = json.loads(data)
                    meta["taxonomy_sha256"] = "0" * 64
                    data = json.dumps(meta).encode()
                zout.writestr(info, data)
    return out


# ====================================================================== soak (short CI run)

SOAK = {"SIM_HIRO_ONE_SA_SUCCESS": 3, "SIM_HIRO_ONE_SA_ERROR_CHARAC": 4,
        "REAL_HIRO_ONE_SA_SUCCESS": 2, "REAL_HIRO_ONE_SA_ERROR_CHARAC": 1}


def test_soak_back_to_back(data_dir, bundle):
    """10 dev trials back to back, twice (20 trials), one player (sequence numbers run on):
    verdicts == states reached + ends, no sample lost or rejected, memory flat."""
    from rcbht_monitor.io.trials import find_trials

    trials = []
    for ds, k in SOAK.items():
        found, _ = find_trials(data_dir / ds)
        trials += [load_trial(f) for f in found[:: max(1, len(found) // k)][:k]]
    want = {t.id: offline(bundle, t) for t in trials}
    expected_count = sum(len(t.reached_states()) + 1 for t in trials)
    chain = Chain(bundle, slim=True)
    seq = 0
    marks = []
    gc.collect()
    tracemalloc.start()
    try:
        for rnd in range(2):
            for t in trials:
                events = publish(t, seq0=seq, offset_ns=(rnd * len(trials) + 1) * 10**11)
                seq += len(t.t)
                deliver(chain, events)
            gc.collect()
            marks.append(tracemalloc.get_traced_memory())
            tracemalloc.reset_peak()
    finally:
        tracemalloc.stop()
    assert len(chain.verdicts) == 2 * expected_count
    half = chain.verdicts[:expected_count], chain.verdicts[expected_count:]
    for part in half:
        got = defaultdict(list)
        for v in part:
            got[v["trial"]].append(tuple(v[k] for k in KEYS))
        assert dict(got) == want
    assert all(v["complete"] and not v["flags"] for v in chain.verdicts)
    assert chain.seg.lost == 0 and chain.seg.rejected == 0
    ends = [m["n_samples"] for m in chain.checkpoints if m["checkpoint"] == "end"]
    assert ends == [len(t.t) for t in trials] * 2  # every sample encoded
    (cur1, peak1), (cur2, peak2) = marks
    assert cur2 - cur1 < min(256 * 1024, 0.25 * cur1), (cur1, cur2)
    assert peak2 < 1.25 * peak1, (peak1, peak2)


def test_same_trial_twice_in_a_row_gets_verdicts_twice(data_dir, bundle):
    trial = load_trial(data_dir / SIM_S)
    chain = Chain(bundle)
    for rnd in range(2):
        deliver(chain, publish(trial, offset_ns=rnd * 10**11))
    assert len([m for m in chain.checkpoints if m["checkpoint"] == "end"]) == 2
    assert chain.keys() == offline(bundle, trial) * 2


def test_rejections_flagged_after_many_repeated_states(data_dir, bundle):
    trial = load_trial(data_dir / SIM_S)
    events = publish(trial)
    out, current = [], None
    for ev in events:
        if ev[0] == "state":
            current = ev[1]
        if ev[0] == "wrench":
            k = ev[4] - 1
            if current == "rotation" and k % 10 == 0:  # republished at 20 Hz
                out.append(("state", "rotation", 0))
            if 1700 <= k < 1750:  # 50 NaN samples in Insertion
                ev = (ev[0], ev[1], [math.nan] + ev[2][1:], *ev[3:])
        out.append(ev)
    chain = Chain(bundle)
    deliver(chain, out, source=False)
    assert chain.seg.rejected == 50
    assert [v["checkpoint"] for v in chain.verdicts][-3:] == ["insertion", "mating", "end"]
    for v in chain.verdicts[-3:]:
        assert not v["complete"], v


# ================================================================================= fuzzing

_NAMES = ["approach", "rotation", "insertion", "mating", "end", "idle", " Rotation ",
          "INSERTION", "wobble", ""]
_VALUE = st.one_of(st.floats(-60, 60, allow_nan=False), st.just(math.nan), st.just(math.inf),
                   st.just(-math.inf), st.sampled_from([1e30, -1e30, 1e6, 0.0]))
_STEP = st.sampled_from([5_000_000] * 12 + [1, 0, -5_000_000, -1_000_000_000, 1_000_000_000])
_ROW = st.one_of(st.lists(st.floats(-60, 60, allow_nan=False), min_size=6, max_size=6),
                 st.lists(_VALUE, min_size=6, max_size=6))
_LINE = st.lists(st.floats(-40, 40), min_size=6, max_size=6)
_RUN = st.tuples(st.just("run"), st.integers(1, 80), _LINE, _LINE)  # n samples on a line
_EVENT = st.one_of(
    st.tuples(st.just("w"), _STEP, _ROW),
    _RUN,
    _RUN,
    st.tuples(st.just("s"), st.sampled_from(_NAMES)),
    st.tuples(st.just("tick"), st.sampled_from([0.0, 0.03, 0.06, 1.5])),
)


def _expand(events: list[tuple]) -> list[tuple]:
    """Atomic events: a run becomes n samples 5 ms apart on a line (y0 + slope * t)."""
    out: list[tuple] = []
    for ev in events:
        if ev[0] == "run":
            _, n, y0, slope = ev
            out += [("w", 5_000_000, [a + b * 0.005 * k for a, b in zip(y0, slope)])
                    for k in range(n)]
        else:
            out.append(ev)
    return out
_FUZZ = settings(max_examples=80, deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@contextmanager
def _fake_clock():
    """The cores' wall clock under test control (hypothesis cannot use function fixtures)."""
    clk = types.SimpleNamespace(now=1000.0)
    saved = online.time
    online.time = _time_module(lambda: clk.now)
    try:
        yield clk
    finally:
        online.time = saved


class _Model:
    """Independent count of the samples accepted by the current trial."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.t0: int | None = None
        self.last = -math.inf
        self.count = 0
        self.rejected = 0

    def sample(self, stamp: int, row: list[float]) -> None:
        if self.t0 is None:
            self.t0 = stamp
        t = (stamp - self.t0) / 1e9
        if all(math.isfinite(v) and abs(v) <= MAX_ABS for v in row) and t > self.last:
            self.count += 1
            self.last = t
        else:
            self.rejected += 1


def _check_invariants(chain: Chain) -> None:
    seen = set()
    for v in chain.verdicts:
        key = (v["trial"], v["checkpoint"])
        assert key not in seen, f"two verdicts for {key}"
        seen.add(key)
        p = v["p_failure"]
        assert (math.isnan(p) and v["verdict"] == "unknown") or \
            (0.0 <= p <= 1.0 and v["verdict"] == ("failure" if p >= 0.5 else "success"))
        if incomplete(v["flags"]):
            assert not v["complete"]
    # every checkpoint reached the monitor: a verdict unless its (trial, state) had one
    assert len(seen) == len({(m["trial"], m["checkpoint"]) for m in chain.checkpoints})


@_FUZZ
@given(st.lists(_EVENT, min_size=4, max_size=60))
def test_fuzz_chain_model(bundle, events):
    """Samples fed in arrival order (reorder 0, no source stamps): every checkpoint's
    n_samples equals an independent count of the samples the trial accepted so far, and a
    trial with a rejected sample never gets a complete verdict."""
    model = _Model()
    with _fake_clock() as clk:
        chain = Chain(bundle, reorder=0, skip_known=True)
        stamp = 10**12
        for ev in _expand(events):
            if ev[0] == "w":
                stamp += ev[1]
                clk.now += 0.001
                out = chain.wrench(stamp, ev[2])
            elif ev[0] == "s":
                out = chain.state(ev[1])
            else:
                clk.now += ev[1]
                out = chain.tick(1.0)
            for m in out:  # in emission order; the sample itself is encoded after them
                if m["kind"] == "trial_start":
                    model.reset()
                elif m["kind"] == "checkpoint":
                    assert m["n_samples"] == model.count, (m["checkpoint"], m["n_samples"])
                    if model.rejected:
                        assert incomplete(m["flags"]), m["flags"]
            if ev[0] == "w":
                model.sample(stamp, ev[2])
        out = chain.end("fuzz done")
        for m in out:
            if m["kind"] == "checkpoint":
                assert m["n_samples"] == model.count
                assert incomplete(m["flags"]) or not model.rejected
    _check_invariants(chain)
    event(f"verdicts={min(len(chain.verdicts), 10)} known={bool(chain.known)}")


_ANNOUNCE = st.one_of(st.tuples(st.just("s"), st.sampled_from(_NAMES)),
                      st.tuples(st.just("trial"), st.just("")))
_PUB = st.one_of(st.tuples(st.just("w"), _STEP, _ROW), _RUN, _RUN, _ANNOUNCE,
                 st.tuples(st.just("tick"), st.sampled_from([0.0, 0.06, 1.5])))


@_FUZZ
@given(st.lists(st.tuples(_PUB, st.integers(0, 30)), min_size=4, max_size=60),
       st.sampled_from([0, 1, 5, 20]))
def test_fuzz_chain_reordered(bundle, published, reorder):
    """Announcements overtaken by 0..30 samples (source stamps), any reorder depth, trial
    names: no exception, one verdict per (trial, checkpoint), n_samples never decreases in a
    trial, and every sample delivered is encoded or counted as rejected."""
    arrivals: list[tuple] = []
    held: list[list] = []
    stamp, names = 10**12, 0
    atoms = [(a, late) for ev, late in published for a in _expand([ev])]
    for src, (ev, late) in enumerate(atoms, start=1):
        if ev[0] == "w":
            stamp += ev[1]
            arrivals.append(("w", stamp, ev[2], src))
            for h in held:
                h[0] -= 1
            arrivals += [h[1] for h in held if h[0] <= 0]
            held = [h for h in held if h[0] > 0]
        elif ev[0] == "tick":
            arrivals.append(ev)
        else:
            if ev[0] == "trial":
                names += 1
                ev = ("trial", f"fuzz-{names}")
            item = (*ev, src)
            if late:
                held.append([late, item])
            else:
                arrivals.append(item)
    arrivals += [h[1] for h in held]
    with _fake_clock() as clk:
        chain = Chain(bundle, reorder=reorder, skip_known=True)
        for ev in arrivals:
            if ev[0] == "w":
                clk.now += 0.001
                chain.wrench(ev[1], ev[2], ev[3])
            elif ev[0] == "s":
                chain.state(ev[1], ev[2])
            elif ev[0] == "trial":
                chain.trial(ev[1], ev[2])
            else:
                clk.now += ev[1]
                chain.tick(1.0)
        clk.now += 0.5
        chain.tick(1.0)
        chain.end("fuzz done")
    _check_invariants(chain)
    last: dict[str, int] = {}
    ended = 0
    for m in chain.emitted:
        assert m["n_samples"] >= last.get(m["trial"], 0)
        last[m["trial"]] = m["n_samples"]
        ended += m["n_samples"] if m["checkpoint"] == "end" else 0
    delivered = sum(ev[0] == "w" for ev in arrivals)
    assert ended + chain.seg.rejected == delivered  # no sample lost
    assert not chain.seg.queue and not chain.seg.pending
    event(f"verdicts={min(len(chain.verdicts), 10)} known={bool(chain.known)}")


# ====================================================================== DDS: node processes

def _spawn(script: str, *ros_args: str, domain: int) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    return subprocess.Popen([str(BIN / script), "--ros-args", *ros_args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()


@pytest.mark.ros
def test_soak_script_short_variant(ros, data_dir, tmp_path):
    """The CI variant of benchmarks/soak.py (the hour-long soak through the node graph as
    processes): 8 trials twice at 1 kHz; nothing lost, every verdict and alarm as predicted,
    the memory series reported."""
    out = tmp_path / "soak.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "soak.py"), str(data_dir),
                           "--trials", "8", "--repeat", "2", "--memory-every", "5",
                           "--domain", str(ros.domain_id), "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    report = json.loads(out.read_text())
    assert proc.returncode == 0, (proc.stdout[-2000:], proc.stderr[-2000:])
    assert report["lost_samples"] == 0 and report["samples_published"] > 0
    assert report["verdicts"] == report["expected_verdicts"] > 0
    assert report["verdicts_equal_predict"] and report["node_died"] is None
    assert report["graph_ready_s"] is not None  # every node listened before the first sample
    mem = report["memory_summary_mib"]
    assert set(mem) == {"primitive_segmenter", "behavior_composer", "anytime_composer",
                        "failure_monitor"}
    assert all(m["warm"] > 0 and m["end"] > 0 for m in mem.values())


@pytest.mark.ros
@pytest.mark.parametrize("kind, message", [
    ("truncated", "truncated or corrupt"),
    ("taxonomy", "was trained with other taxonomy constants"),
])
def test_failure_monitor_refuses_bad_bundle(ros, tmp_path, kind, message):
    bad = _bad_bundle(tmp_path, kind)
    if kind == "taxonomy":  # only the fingerprint differs: the taxonomy check refuses it
        from rcbht_monitor.learn.bundle import ModelBundleError

        with pytest.raises(ModelBundleError, match="retrain it"):
            load_bundle(bad)
    proc = _spawn("failure_monitor", "-p", f"model:={bad}", domain=ros.domain_id)
    try:
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode not in (0, None)
    assert message in out and str(bad) in out, out[-2000:]


def _listen(ros):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus

    from rcbht_monitor.nodes.common import TOPICS, latched
    from rcbht_monitor.nodes.verdicts import parse_status

    got: list[dict] = []

    def on_status(stm) -> None:
        d = parse_status(stm)
        values = {kv.key: kv.value for kv in stm.values}
        d.update(level=stm.level, flags=values.get("flags", ""), model=values.get("model", ""))
        got.append(d)

    node = rclpy.create_node("fault_listener", context=ros.context)
    node.create_subscription(DiagnosticStatus, TOPICS["verdict"], on_status, latched(10))
    ros.add(node)
    return node, got


def _graph_ready(node) -> bool:
    return all([node.get_subscriptions_info_by_topic("/wrench"),
                node.get_subscriptions_info_by_topic("/rcbht/primitives"),
                node.get_publishers_info_by_topic("/rcbht/state_summary"),
                node.get_subscriptions_info_by_topic("/rcbht/state_summary"),
                node.get_publishers_info_by_topic("/rcbht/verdict")])


def _kill_and_restart(ros, bundle, data_dir, victim: str):
    """Segmenter, composer and monitor as processes; a player with a long and a short trial
    (rate 5); SIGKILL ``victim`` after the long trial's insertion verdict and restart it.
    Returns (verdicts before the kill, verdicts after, long trial, short trial)."""
    long_trial, short = load_trial(data_dir / REAL_LONG), load_trial(data_dir / SIM_S)
    node, got = _listen(ros)
    args = {"primitive_segmenter": ("-p", "wrench_qos:=reliable")}  # no drops on a busy host
    scripts = ("primitive_segmenter", "behavior_composer", "failure_monitor")
    procs = {s: _spawn(s, *args.get(s, ()), domain=ros.domain_id) for s in scripts}
    extra: list[subprocess.Popen] = []
    try:
        assert ros.spin_until(lambda: _graph_ready(node), timeout=40), "graph did not start"
        extra.append(_spawn("wrench_player", "-p", f"trial:={long_trial.path}{os.pathsep}"
                            f"{short.path}", "-p", "rate:=5.0", "-p", "start_delay:=0.5",
                            domain=ros.domain_id))
        assert ros.spin_until(lambda: any(v["checkpoint"] == "insertion" for v in got),
                              timeout=40), got
        before = len(got)
        procs[victim].kill()  # SIGKILL: no clean shutdown, nothing flushed
        procs[victim].wait(timeout=5)
        extra.append(procs[victim])
        procs[victim] = _spawn(victim, *args.get(victim, ()), domain=ros.domain_id)
        assert ros.spin_until(lambda: any(v["trial"] == short.id and v["checkpoint"] == "end"
                                          for v in got), timeout=60), got
        ros.spin_until(lambda: False, timeout=0.5)
    finally:
        _stop([*procs.values(), *extra])
    return got[:before], got[before:], long_trial, short


def _check_restart(bundle, first, after, long_trial, short, flag):
    from diagnostic_msgs.msg import DiagnosticStatus

    want_long = {w[0]: w for w in offline(bundle, long_trial)}
    assert [v["checkpoint"] for v in first] == ["approach", "rotation", "insertion"]
    assert all(v["complete"] and tuple(v[k] for k in KEYS) == want_long[v["checkpoint"]]
               for v in first)
    affected = [v for v in after if v["trial"] != short.id]
    for v in affected:  # the killed trial: WARN and incomplete, or nothing at all
        assert not v["complete"] and v["level"] == DiagnosticStatus.WARN, affected
        assert flag in v["flags"], v
    seen = [(v["trial"], v["checkpoint"]) for v in first + after]
    assert len(seen) == len(set(seen)), seen
    nxt = [v for v in after if v["trial"] == short.id]
    assert [tuple(v[k] for k in KEYS) for v in nxt] == offline(bundle, short), \
        [(v["checkpoint"], v["p_failure"], v["complete"], v["flags"]) for v in nxt]
    assert all(v["complete"] and v["level"] in (DiagnosticStatus.OK, DiagnosticStatus.ERROR)
               for v in nxt)
    assert all(f"sha256:{bundle.file_sha256}" in v["model"] for v in first + after)


@pytest.mark.ros
def test_composer_killed_mid_trial(ros, data_dir, bundle):
    """SIGKILL the behavior_composer mid-trial and restart it: the rest of that trial is
    WARN/incomplete ('primitives-missing'), the next trial is exact; every verdict carries
    the bundle's SHA-256."""
    first, after, long_trial, short = _kill_and_restart(ros, bundle, data_dir,
                                                        "behavior_composer")
    _check_restart(bundle, first, after, long_trial, short, "primitives-missing")


@pytest.mark.ros
def test_segmenter_killed_mid_trial(ros, data_dir, bundle):
    first, after, long_trial, short = _kill_and_restart(ros, bundle, data_dir,
                                                        "primitive_segmenter")
    _check_restart(bundle, first, after, long_trial, short, "joined-mid-trial")


@pytest.mark.ros
def test_player_killed_and_restarted_mid_trial(ros, data_dir, bundle):
    """SIGKILL the wrench_player in the long trial's Mating and start a new player with the
    short trial: the interrupted trial's last verdicts are WARN ('interrupted', by the
    timeout or the next trial's name), never confident; the next trial is exact."""
    from diagnostic_msgs.msg import DiagnosticStatus

    long_trial, short = load_trial(data_dir / REAL_LONG), load_trial(data_dir / SIM_S)
    node, got = _listen(ros)
    scripts = ("primitive_segmenter", "behavior_composer", "failure_monitor")
    args = {"primitive_segmenter": ("-p", "wrench_qos:=reliable")}
    procs = [_spawn(s, *args.get(s, ()), domain=ros.domain_id) for s in scripts]
    try:
        assert ros.spin_until(lambda: _graph_ready(node), timeout=40), "graph did not start"
        player = _spawn("wrench_player", "-p", f"trial:={long_trial.path}", "-p", "rate:=5.0",
                        "-p", "start_delay:=0.5", domain=ros.domain_id)
        procs.append(player)
        assert ros.spin_until(lambda: any(v["checkpoint"] == "insertion" for v in got),
                              timeout=40), got
        player.kill()
        player.wait(timeout=5)
        procs.append(_spawn("wrench_player", "-p", f"trial:={short.path}", "-p", "rate:=5.0",
                            "-p", "start_delay:=0.5", domain=ros.domain_id))
        assert ros.spin_until(lambda: any(v["trial"] == short.id and v["checkpoint"] == "end"
                                          for v in got), timeout=60), got
    finally:
        _stop(procs)
    want_long = {w[0]: w for w in offline(bundle, long_trial)}
    first = [v for v in got if v["trial"] == long_trial.id]
    assert [v["checkpoint"] for v in first][:3] == ["approach", "rotation", "insertion"]
    assert all(v["complete"] and tuple(v[k] for k in KEYS) == want_long[v["checkpoint"]]
               for v in first[:3])
    cut = first[3:]
    assert [v["checkpoint"] for v in cut] == ["mating", "end"], cut
    for v in cut:
        assert not v["complete"] and v["level"] == DiagnosticStatus.WARN, v
        assert "interrupted:" in v["flags"], v
    nxt = [v for v in got if v["trial"] == short.id]
    assert [tuple(v[k] for k in KEYS) for v in nxt] == offline(bundle, short)
    assert all(v["complete"] for v in nxt)


@pytest.mark.ros
@pytest.mark.parametrize("order", ["name-first", "history-first", "samples-first"])
def test_segmenter_restart_order(ros, data_dir, bundle, order):
    """The restarted segmenter's callbacks driven in-process in the orders DDS can deliver
    them: latched trial name and state (history) versus the first live samples. Samples that
    come first wait (``startup_hold``) for the history, so the fragment is always flagged."""
    from geometry_msgs.msg import WrenchStamped
    from std_msgs.msg import String

    from rcbht_monitor.nodes.primitive_segmenter import PrimitiveSegmenter

    trial = load_trial(data_dir / REAL_LONG)
    k0 = int(np.searchsorted(trial.t, 12.0))  # in Mating
    chain = Chain(bundle)  # the first segmenter (a core), the composer and the monitor
    events = publish(trial)
    deliver(chain, events[:next(i for i, ev in enumerate(events)
                                if ev[0] == "wrench" and ev[4] == k0 + 1)])
    assert [v["checkpoint"] for v in chain.verdicts] == ["approach", "rotation", "insertion"]
    before = len(chain.verdicts)
    node = ros.add(PrimitiveSegmenter(context=ros.context))  # the segmenter restarted
    node.send = chain.route  # the composer and the monitor survived
    t0 = node.started_ns

    def sample(k: int) -> None:
        msg = WrenchStamped()
        ns = 10**18 + round(float(trial.t[k]) * 1e9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
        f, m = msg.wrench.force, msg.wrench.torque
        f.x, f.y, f.z, m.x, m.y, m.z = (float(v) for v in trial.wrench[k])
        node.on_wrench(msg, {"source_timestamp": t0 + 1000 + k,
                             "publication_sequence_number": k + 1})

    def name() -> None:
        node.on_trial(String(data=trial.id), {"source_timestamp": t0 - 10**10})

    def history() -> None:
        node.on_state(String(data="mating"), {"source_timestamp": t0 - 5 * 10**9})
        node.on_tick()

    early = {"name-first": 10, "history-first": 0, "samples-first": 50}[order]
    try:
        if order != "samples-first":
            name()
        if order == "history-first":
            history()
        for k in range(k0, k0 + early):
            sample(k)
        if order == "samples-first":
            name()
        if order != "history-first":
            history()
        for k in range(k0 + early, k0 + 1000):
            sample(k)
        node.on_state(String(data="end"), {})
    finally:
        node.send = lambda msgs: None  # the fixture's close() must not route again
    after = chain.verdicts[before:]
    assert [v["checkpoint"] for v in after] == ["mating", "end"], after  # in the right state
    assert all(not v["complete"] and "joined-mid-trial" in v["flags"] for v in after), \
        [(v["trial"], v["checkpoint"], v["verdict"], v["complete"]) for v in after]


def test_sample_later_than_end_hold_is_dropped_not_a_new_trial(data_dir, bundle, clock):
    """The end applies after end_hold of quiet; a sample published before it that arrives
    later still belongs to the ended trial: dropped and counted, no fragment trial starts."""
    trial = load_trial(data_dir / SIM_S)
    events = publish(trial, end=False)
    *head, straggler = events  # the last sample arrives after the end was applied
    deliver(chain := Chain(bundle), head)
    chain.state("end", straggler[3] + 1)  # published after the straggler
    clock.advance(chain.seg.hold + 0.01)
    chain.tick()
    assert chain.seg.trial is None and chain.starts == [trial.id]
    n = len(chain.checkpoints)
    chain.wrench(straggler[1], straggler[2], straggler[3], straggler[4])
    clock.advance(5.0)
    chain.tick()
    assert chain.seg.after_end == 1 and chain.starts == [trial.id]
    assert len(chain.checkpoints) == n and chain.seg.trial is None
