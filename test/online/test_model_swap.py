"""The live model swap in the monitor core (no ROS): the running trial finishes on the old
bundle, its late messages included, the next trial is judged by the new one, nothing lost or
doubled; both as `rcbht predict` gives them."""

from __future__ import annotations

import pytest

from rcbht_monitor.io.trials import load_trial
from rcbht_monitor.online.model_swap import SwappingMonitor
from rcbht_monitor.online.validation import Runs

from helpers.chain import KEYS, SIM_F, SIM_S, Chain, deliver, publish
from helpers.decisions import with_thresholds


class Recorder:
    """Stands in for the monitor core of a :class:`Chain`: keeps what the monitor gets."""

    def __init__(self) -> None:
        self.got: list[tuple[str, dict]] = []

    def announce(self, msg: dict) -> list:
        self.got.append(("announce", msg))
        return []

    def summary(self, msg: dict) -> None:
        self.got.append(("summary", msg))

    def prefix(self, msg: dict) -> tuple[None, None]:
        self.got.append(("prefix", msg))
        return None, None


def _monitor_input(bundle, trials) -> list[tuple[str, dict]]:
    chain = Chain(bundle)
    chain.mon = Recorder()
    for trial in trials:
        deliver(chain, publish(trial))
    return chain.mon.got


def _feed(mon: SwappingMonitor, items) -> list[dict]:
    out = []
    for kind, msg in items:
        if kind == "announce":
            for k, m, _ in mon.announce(msg):
                items_out = [mon.summary(m)] if k == "summary" else [mon.prefix(m)[1]]
                out += [v for v in items_out if v is not None]
        elif kind == "summary":
            v = mon.summary(msg)
            out += [v] if v is not None else []
        else:
            alarm = mon.prefix(msg)[1]
            out += [alarm] if alarm is not None else []
    return out


FIELDS = (*KEYS, "outcome")  # the outcome: where a bundle of other thresholds differs


def _keys(verdicts, trial) -> list[tuple]:
    return [tuple(v[k] for k in FIELDS) for v in verdicts if v["trial"] == trial.id
            and v["checkpoint"] != "alarm"]


def offline(bundle, trial) -> list[tuple]:
    """`rcbht predict`'s state verdicts of the trial."""
    return _keys(bundle.predict_trial(trial, anytime=False), trial)


@pytest.fixture(scope="module")
def trials(data_dir):
    return load_trial(data_dir / SIM_S), load_trial(data_dir / SIM_F)


def test_swap_mid_trial_takes_effect_at_the_next_trial(trials, bundle):
    """Swapped after the first state of A, with A's end summary arriving after B's start:
    A is judged by the old bundle (anytime alarm included), B by the new one."""
    a, b = trials
    new = with_thresholds(bundle, fail=1.0)  # never confident of a failure, no anytime model
    items = _monitor_input(bundle, [a, b])
    first_summary = next(i for i, (k, _) in enumerate(items) if k == "summary")
    b_start = next(i for i, (k, m) in enumerate(items) if k == "announce" and m["trial"] == b.id)
    late = max(i for i, (k, m) in enumerate(items[:b_start]) if k == "summary")
    mon = SwappingMonitor(bundle, announced=Runs())
    got = _feed(mon, items[:first_summary + 1])
    assert mon.swap(new) is None and mon.current is bundle
    order = [*items[first_summary + 1:late], *items[late + 1:b_start + 1], items[late],
             *items[b_start + 1:]]
    got += _feed(mon, order)
    assert _keys(got, a) == offline(bundle, a) and _keys(got, b) == offline(new, b)
    assert [v for v in got if v["trial"] == b.id and v["checkpoint"] == "alarm"] == []
    alarms_a = [v for v in got if v["trial"] == a.id and v["checkpoint"] == "alarm"]
    assert len(alarms_a) == (bundle.anytime_alarm(a) is not None)
    assert offline(new, b) != offline(bundle, b)  # the two bundles do judge B differently
    [sw] = mon.swaps
    assert (sw.old, sw.new, sw.trial) == (bundle, new, b.id) and mon.current is new
    assert mon.pending is None and mon.bundle is new


def test_a_second_swap_before_the_next_trial_replaces_the_first(trials, bundle):
    a, _ = trials
    first, second = with_thresholds(bundle, fail=1.0), with_thresholds(bundle, fail=0.0)
    mon = SwappingMonitor(bundle, announced=Runs())
    assert mon.swap(first) is None and mon.swap(second) is first
    got = _feed(mon, _monitor_input(bundle, [a]))
    assert _keys(got, a) == offline(second, a)
    assert [(s.old, s.new) for s in mon.swaps] == [(bundle, second)]
