"""The online cores (no ROS): segmenter -> composer -> monitor verdicts equal `rcbht predict`."""

from __future__ import annotations

import json

import pytest

from rcbht_monitor.model import load_bundle
from rcbht_monitor.online import ComposerCore, MonitorCore, SegmenterCore
from rcbht_monitor.trials import find_trials, load_trial


def replay(trial, cores, shuffle_state=0, source=True):
    """Feed a trial as the player publishes it: states just before their first sample."""
    seg, comp, mon = cores
    seg.set_trial_name(trial.id)
    states = trial.reached_states()
    verdicts, j = [], 0

    def route(msgs):
        for m in msgs:
            m = json.loads(json.dumps(m))  # what crosses the wire
            if m["kind"] == "checkpoint":
                v = mon.summary(json.loads(json.dumps(comp.checkpoint(m))))
                if v:
                    verdicts.append(v)
            else:
                comp.primitive(m)

    for k, (t, row) in enumerate(zip(trial.t, trial.wrench)):
        while j < len(states) and states[j][1] == t:
            route(seg.state(states[j][0], (2 * k + 1) if source else 0))
            j += 1
        route(seg.wrench(round(t * 1e9), row.tolist(), 2 * k + 2))
    route(seg.state("end"))
    return verdicts


@pytest.fixture(scope="module")
def bundle():
    return load_bundle()


@pytest.fixture
def cores(bundle):
    return SegmenterCore(bundle.config), ComposerCore(bundle.config), MonitorCore(bundle)


def _some_trials(data_dir, n_per=3):
    out = []
    for ds in sorted(p.name for p in data_dir.iterdir() if p.is_dir()):
        found, _ = find_trials(data_dir / ds)
        out += found[:: max(1, len(found) // n_per)][:n_per]
    return out


def test_online_verdicts_equal_predict(data_dir, cores):
    bundle = cores[2].bundle
    for folder in _some_trials(data_dir):
        trial = load_trial(folder)
        online = [(v["checkpoint"], v["verdict"], v["p_failure"], v["failure_class"])
                  for v in replay(trial, cores)]
        offline = [(v["checkpoint"], v["verdict"], v["p_failure"], v["failure_class"])
                   for v in bundle.predict_trial(trial)]
        assert online == offline, trial.id


def test_state_overtaking_samples_lands_exactly(data_dir, cores):
    """The state message arrives after 5 samples published after it: still exact."""
    trial = load_trial(data_dir / "SIM_HIRO_ONE_SA_SUCCESS" / "20160911-2207-SideApproach-S")
    seg, comp, mon = cores
    seg.set_trial_name(trial.id)
    states = dict((t, n) for n, t in trial.reached_states())
    delayed, verdicts = [], []
    for k, (t, row) in enumerate(zip(trial.t, trial.wrench)):
        if t in states:
            delayed.append((k + 5, states[t], 2 * k + 1))
        msgs = seg.wrench(round(t * 1e9), row.tolist(), 2 * k + 2)
        for _when, name, src in [d for d in delayed if d[0] == k]:
            msgs += seg.state(name, src)
        for m in msgs:
            if m["kind"] == "checkpoint":
                verdicts.append(mon.summary(comp.checkpoint(m)))
            else:
                comp.primitive(m)
    for m in seg.state("end"):
        if m["kind"] == "checkpoint":
            verdicts.append(mon.summary(comp.checkpoint(m)))
        else:
            comp.primitive(m)
    offline = mon.bundle.predict_trial(trial)
    assert [(v["checkpoint"], v["p_failure"]) for v in verdicts] == \
        [(v["checkpoint"], v["p_failure"]) for v in offline]
    assert all(v["complete"] for v in verdicts), [v["flags"] for v in verdicts]
