"""Wrench stream faults: rejected samples, bad stamps, gaps, bursts, lost samples, late samples."""

from __future__ import annotations

import math

import pytest

from rcbht_monitor.io.trials import Trial, load_trial

from helpers.chain import KEYS, SIM_F, SIM_S, Chain, deliver, in_bursts, offline, publish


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
