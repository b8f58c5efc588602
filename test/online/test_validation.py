"""The checks on every message a node takes (ROS-free): limits, schemas, announced runs,
flapping input, spoofed summaries."""

from __future__ import annotations

import json

import pytest

from rcbht_monitor.io.trials import load_trial
from rcbht_monitor.online import validation as v
from rcbht_monitor.online.composer import ComposerCore
from rcbht_monitor.online.segmenter import segmenter_messages

from helpers.chain import SIM_F, SIM_S, Chain, deliver, offline, publish


@pytest.fixture(scope="module")
def wire(data_dir, bundle):
    """One trial's real messages on each JSON topic, as sent."""
    msgs = segmenter_messages(load_trial(data_dir / SIM_F), bundle.config, eval_period=0.1)
    comp = ComposerCore(bundle.config)
    out: dict[str, list[str]] = {"segmenter": [], "summary": [], "prefix": []}
    for m in msgs:
        out["segmenter"].append(json.dumps(m))
        if m["kind"] == "checkpoint":
            out["summary"].append(json.dumps(comp.checkpoint(m)))
        elif m["kind"] == "prefix":
            out["prefix"].append(json.dumps(comp.prefix(m)))
        else:
            comp.primitive(m)
    return out


CHECK = {"segmenter": v.segmenter_message, "summary": v.summary_message,
         "prefix": v.prefix_message}


def test_real_messages_pass(wire):
    for topic, texts in wire.items():
        assert texts and all(CHECK[topic](t) == json.loads(t) for t in texts), topic


@pytest.mark.parametrize("text, reason", [
    ("not json", "not-json"), ("[]", "not-object"), ("{}", "schema"), ("7", "not-object"),
    ("1" * 300_000, "too-large"), ('{"a": ' + "9" * 1000 + "}", "number-too-long"),
    ('{"a": 1.' + "5" * 100 + "}", "number-too-long"),
    ("[" * 5000 + "]" * 5000, "too-deep"), ('{"a":' * 20 + "1" + "}" * 20, "too-deep"),
    (b"bytes", "not-text"),
])
def test_hostile_texts_rejected(text, reason):
    for check in CHECK.values():
        with pytest.raises(v.InvalidMessageError) as e:
            check(text)
        assert e.value.reason == reason


def test_wrong_fields_rejected(wire):
    """Every field a consumer reads, of the wrong type or shape: rejected."""
    unread = {"schema", "kind", "why", "rejected", "state_sent"}
    for topic, texts in wire.items():
        for text in texts[:60]:
            data = json.loads(text)
            for key in set(data) - unread:
                for bad in ([[[]]], {"a": "b"}):
                    with pytest.raises(v.InvalidMessageError):
                        CHECK[topic](json.dumps({**data, key: bad}))
            with pytest.raises(v.InvalidMessageError, match="missing-field"):
                CHECK[topic](json.dumps({k: x for k, x in data.items() if k != "trial"}))


def test_names_limited():
    assert v.state_name("  rotation ") == "rotation"
    with pytest.raises(v.InvalidMessageError, match="name-too-long"):
        v.state_name("x" * (v.MAX_STATE_NAME + 1))
    assert v.trial_name(" a ") == ("a", False)
    name, cut = v.trial_name("t" * 1_000_000)
    assert cut and len(name) == v.MAX_TRIAL_NAME


def test_runs_in_order():
    runs = v.Runs()
    assert runs.announce({"trial": "a", "run": "ab-2-x"})
    assert not runs.announce({"trial": "a", "run": "ab-2-x"})  # the latched copy again
    with pytest.raises(v.InvalidMessageError, match="replayed-run"):
        runs.announce({"trial": "old", "run": "ab-1-y"})
    assert runs.announce({"trial": "b", "run": "cd-1-z"})  # a restarted segmenter
    assert runs.known({"trial": "b", "run": "cd-1-z"}) and not runs.known({"run": "ab-3-q"})
    with pytest.raises(v.InvalidMessageError, match="run-mismatch"):
        runs.known({"trial": "other", "run": "cd-1-z"})
    with pytest.raises(v.InvalidMessageError, match="bad-run"):
        runs.announce({"trial": "a", "run": "no-number-x"})


def test_input_stats_warn_then_clear(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(v.time, "monotonic", lambda: now[0])
    stats = v.InputStats(log_every=5.0, quiet=5.0)
    assert stats.status() is None
    assert stats.count("t", "not-json") and not stats.count("t", "not-json")
    warn, values = stats.status()
    assert warn and values == {"t not-json": "2"}
    now[0] += 6
    assert stats.count("t", "not-json")  # logged again after log_every
    now[0] += 6
    assert stats.status()[0] is False and stats.status() is None  # one OK, then nothing


def _spoofed(bundle, data_dir, run: str) -> dict:
    """A well-formed failure summary of a trial that never ran."""
    msgs = segmenter_messages(load_trial(data_dir / SIM_F), bundle.config)
    comp = ComposerCore(bundle.config)
    for m in msgs:
        if m["kind"] == "checkpoint" and m["checkpoint"] == "end":
            s = comp.checkpoint(m)
        elif m["kind"] in ("primitive", "trial_start"):
            comp.primitive(m)
    return {**json.loads(json.dumps(s)), "trial": "never-ran", "run": run}


def test_spoofed_summary_gets_no_verdict_and_no_alarm(data_dir, bundle):
    """A summary of a run never announced waits, and is dropped two announcements later;
    the next trial is exact; a replay of an old run's summary never becomes current."""
    chain = Chain(bundle)
    fake = _spoofed(bundle, data_dir, "feedbeef-1-00000000")
    assert v.summary_message(json.dumps(fake)) == fake  # well formed
    assert chain.mon.summary(fake) is None and not chain.mon.alarm
    trial, other = load_trial(data_dir / SIM_S), load_trial(data_dir / SIM_F)
    deliver(chain, publish(trial) + publish(other))
    assert chain.mon.dropped == 1 and not chain.mon.held
    assert "never-ran" not in {v["trial"] for v in chain.verdicts}
    assert chain.keys(trial.id) == offline(bundle, trial)
    old = chain.checkpoints[0]  # the first trial's approach, replayed: judged already
    assert chain.mon.summary(chain.comp.checkpoint(old)) is None


def test_flapping_state_topic_gives_no_confident_verdict(data_dir, bundle, clock):
    """approach/end flapping at 1 kHz: fragments are WARN too-short or (in the storm) get no
    verdict at all; the storm is counted once; the alarm never latches; the next trial is
    exact."""
    chain = Chain(bundle, reorder=0)
    stamp = 10**12
    for k in range(400):
        chain.state("approach")
        stamp += 1_000_000
        clock.advance(0.001)
        chain.wrench(stamp, [float(k % 7)] * 6)
        chain.state("end")
    assert chain.seg.storms == 1 and chain.seg.storm_dropped > 300
    assert all(not v["complete"] and any(f.startswith("too-short") for f in v["flags"])
               for v in chain.verdicts)
    assert not chain.mon.alarm
    clock.advance(3.0)  # the storm is over
    trial = load_trial(data_dir / SIM_F)
    before = len(chain.verdicts)
    deliver(chain, publish(trial))
    assert chain.keys(trial.id) == offline(bundle, trial)
    assert all(v["complete"] for v in chain.verdicts[before:]) and chain.mon.alarm


def test_empty_trial_name_never_ends_a_trial(data_dir, bundle):
    trial = load_trial(data_dir / SIM_S)
    events = publish(trial)
    mid = len(events) // 2
    chain = Chain(bundle)
    deliver(chain, events[:mid] + [("trial", "", 0), ("trial", "   ", 0)] + events[mid:])
    assert chain.starts == [trial.id] and chain.keys() == offline(bundle, trial)
    chain.trial("")
    deliver(chain, publish(trial, name=False))
    assert chain.starts[-1] == "trial-2"  # a generated name
