"""Controller-state faults: unknown, repeated, skipped, early and late states; tiny
checkpoints; a segmenter and a model on different profiles."""

from __future__ import annotations

import math

import pytest

from rcbht_monitor.io.trials import Trial, load_trial
from rcbht_monitor.online.segmenter import SegmenterCore
from rcbht_monitor.taxonomy import load_config

from helpers.chain import (
    _SOURCE,
    SIM_F,
    SIM_S,
    Chain,
    delay_states,
    deliver,
    offline,
    publish,
    with_states,
)


def _insert_after_sample(events: list[tuple], k: int, new: list[tuple]) -> list[tuple]:
    i = next(i for i, ev in enumerate(events) if ev[0] == "wrench" and ev[4] == k + 1)
    return events[:i + 1] + new + events[i + 1:]


@pytest.mark.parametrize("name", ["wobble", "state4", "home"])
def test_unknown_state_ignored_and_its_verdicts_incomplete(data_dir, bundle, name):
    """A state outside the task is not a state change (the verdicts are predict's), but
    every later verdict of the trial says so and is incomplete (WARN): the controller ran a
    state machine the model was not trained on."""
    trial = load_trial(data_dir / SIM_S)
    events = _insert_after_sample(publish(trial), 1000, [("state", name, 0)])
    chain = Chain(bundle)
    deliver(chain, events, source=False)
    assert chain.keys() == offline(bundle, trial)
    assert chain.verdicts[0]["flags"] == []
    for v in chain.verdicts[1:]:
        assert f"unknown-state:{name}" in v["flags"] and not v["complete"]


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
    flagged = [v for v in chain.verdicts if f"repeated-state:{name} (x3)" in v["flags"]]
    assert flagged and flagged[-1]["checkpoint"] == "end"  # one flag for the three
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
@pytest.mark.parametrize("name", [SIM_S, SIM_F])
def test_wrench_without_any_state(data_dir, bundle, clock, finish, name):
    """No state ever: the trial starts in Approach at its first sample; approach + end, WARN
    `no-states`; not even a failure latches the alarm, and the anytime alarm stays off."""
    trial = load_trial(data_dir / name)
    chain = Chain(bundle)
    deliver(chain, publish(trial, states=[], name=False, end=finish == "end"))
    if finish == "timeout":
        clock.advance(1.5)
        chain.tick(1.0)
    bare = Trial(trial.name, trial.dataset, None, trial.t, trial.wrench, [], trial.outcome)
    want = offline(bundle, bare)
    assert [w[0] for w in want] == ["approach", "end"]
    assert chain.keys() == want
    assert all(not v["complete"] and "no-states" in v["flags"] for v in chain.verdicts)
    assert not chain.mon.alarm and not chain.alarms
    if name == SIM_F:  # a confident failure, had its states come
        assert any(v["outcome"] == "failure" for v in chain.verdicts)


def test_samples_before_the_first_state_are_not_the_trial(data_dir, bundle):
    """A sensor that streams between trials: the samples after one trial's end and before
    the next one's first state make no trial (no verdict, no alarm); the next trial is exact,
    also without trial names."""
    first, second = load_trial(data_dir / SIM_F), load_trial(data_dir / SIM_S)
    chain = Chain(bundle)
    events = publish(first, name=False)
    events[-1] = ("state", "end", next(_SOURCE))  # the end in publication order
    seq = len(first.t)
    idle = [("wrench", round((first.t[-1] + 0.005 * (k + 1)) * 1e9), [0.0] * 6, next(_SOURCE),
             seq + k + 1) for k in range(400)]
    later = round((first.t[-1] + 3.0) * 1e9)
    deliver(chain, events + idle + publish(second, name=False, seq0=seq + 400, offset_ns=later))
    chain.end("test")
    names = [v["trial"] for v in chain.verdicts]
    assert len(set(names)) == 2 and chain.seg.unstated_dropped == 1
    assert chain.keys(names[-1]) == offline(bundle, second)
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
    assert all("no-states" in v["flags"] for v in chain.verdicts)  # never a state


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
