"""The online cores (no ROS): segmenter -> composer -> monitor verdicts equal `rcbht predict`."""

from __future__ import annotations

import json

import pytest

from rcbht_monitor.io.trials import find_trials, load_trial
from rcbht_monitor.online.composer import ComposerCore
from rcbht_monitor.online.monitor import MonitorCore
from rcbht_monitor.online.segmenter import SegmenterCore, segmenter_messages

from helpers.decisions import with_thresholds

FIELDS = ("checkpoint", "verdict", "p_failure", "failure_class", "outcome", "novelty",
          "uncertain_reason", "decision", "t")


def fields(v):
    return tuple(v.get(k) for k in FIELDS)


def wire(msg):
    return json.loads(json.dumps(msg))  # what crosses DDS as a JSON string


def replay(trial, cores, shuffle_state=0, source=True, updates=None):
    """Feed a trial as the player publishes it: states just before their first sample.
    Returns the verdicts and alarms in the order the monitor emits them."""
    seg, comp, mon = cores
    seg.set_trial_name(trial.id)
    states = trial.reached_states()
    verdicts, j = [], 0

    def route(msgs):
        for m in msgs:
            m = wire(m)
            if m["kind"] == "checkpoint":
                v = mon.summary(wire(comp.checkpoint(m)))
                if v:
                    verdicts.append(v)
            elif m["kind"] == "prefix":
                update, alarm = mon.prefix(wire(comp.prefix(m)))
                if updates is not None:
                    updates.append(update)
                if alarm:
                    verdicts.append(alarm)
            else:
                comp.primitive(m)

    for k, (t, row) in enumerate(zip(trial.t, trial.wrench)):
        while j < len(states) and states[j][1] == t:
            route(seg.state(states[j][0], (2 * k + 1) if source else 0))
            j += 1
        route(seg.wrench(round(t * 1e9), row.tolist(), 2 * k + 2))
    route(seg.state("end"))
    return verdicts


@pytest.fixture
def cores(bundle):
    return SegmenterCore(bundle.config), ComposerCore(bundle.config), MonitorCore(bundle)


def _some_trials(data_dir, n_per=3):
    out = []
    for ds in sorted(p.name for p in data_dir.iterdir() if p.is_dir()):
        found, _ = find_trials(data_dir / ds)
        out += found[:: max(1, len(found) // n_per)][:n_per]
    return out


@pytest.mark.slow
def test_online_verdicts_equal_predict(data_dir, cores):
    bundle = cores[2].bundle
    for folder in _some_trials(data_dir):
        trial = load_trial(folder)
        online = [fields(v) for v in replay(trial, cores)]
        offline = [fields(v) for v in bundle.predict_trial(trial)]
        assert online == offline, trial.id


@pytest.mark.slow
@pytest.mark.parametrize("rate", [1000.0, 500.0])
def test_online_verdicts_equal_predict_at_sensor_rates(data_dir, cores, rate):
    """A 1 kHz or 500 Hz sensor (the dev trials interpolated, noise added): the segmenter's
    resampling and the offline readers' give the same verdicts, alarms and p_failure."""
    from rcbht_monitor.io.synthetic import at_rate

    bundle = cores[2].bundle
    for k, folder in enumerate(_some_trials(data_dir, n_per=1)):
        trial = at_rate(load_trial(folder), rate, seed=k)
        online = [fields(v) for v in replay(trial, cores)]
        offline = [fields(v) for v in bundle.predict_trial(trial)]
        assert online == offline, trial.id


@pytest.mark.slow
def test_online_anytime_scores_equal_offline_prefixes(data_dir, cores):
    """Every p_failure update equals the offline prefix model's score on the same grid; the
    alarm fires at the evaluation the offline policy picks (and only there)."""
    from rcbht_monitor.features.prefix import prefix_table

    bundle = cores[2].bundle
    alarms = 0
    for folder in _some_trials(data_dir, n_per=2):
        trial = load_trial(folder)
        updates = []
        replay(trial, cores, updates=updates)
        table = prefix_table(trial, bundle.config, bundle.anytime.eval_period, cache_dir=None)
        offline = [float(bundle.anytime.p_failure_rows(x)[0]) for x in table.X]
        assert [u["t"] for u in updates] == pytest.approx(table.times.tolist(), abs=1e-9)
        assert [u["p_failure"] for u in updates] == offline, trial.id
        first = bundle.anytime.policy.first_alarm_table(table, offline)
        fired = [k for k, u in enumerate(updates) if u["alarm"]]
        assert fired == ([] if first is None else [first]), trial.id
        alarms += len(fired)
    assert alarms, "no trial alarmed: the check above compared nothing but silence"


def _outcomes_and_latch(bundle, trial):
    """The monitor's verdicts of a trial with ``bundle``, whether its alarm latched, and
    ``bundle.predict_trial``."""
    cores = SegmenterCore(bundle.config), ComposerCore(bundle.config), MonitorCore(bundle)
    got = replay(trial, cores)
    return got, cores[2].alarm, bundle.predict_trial(trial)


def test_uncertain_never_latches_a_confident_failure_does(data_dir, bundle):
    """An uncertain outcome (weak evidence, novel input) leaves the alarm down; a confident
    failure latches it; online outcomes equal predict's with either policy."""
    trial = load_trial(data_dir / "SIM_HIRO_ONE_SA_ERROR_CHARAC" / "XX+x0.0074")
    got, latched, offline = _outcomes_and_latch(with_thresholds(bundle, fail=1.0), trial)
    assert [fields(v) for v in got] == [fields(v) for v in offline]
    leaning = [v for v in got if v["verdict"] == "failure"]
    assert leaning and all(v["outcome"] == "uncertain" and
                           v["uncertain_reason"] == "weak-evidence" for v in leaning)
    assert all(v["complete"] for v in got) and not latched
    got, latched, offline = _outcomes_and_latch(with_thresholds(bundle, novelty=0.0), trial)
    assert [fields(v) for v in got] == [fields(v) for v in offline]
    assert {(v["outcome"], v["uncertain_reason"]) for v in got} == {("uncertain",
                                                                      "novel-input")}
    assert not latched
    got, latched, offline = _outcomes_and_latch(with_thresholds(bundle, fail=0.5), trial)
    assert [fields(v) for v in got] == [fields(v) for v in offline]
    assert any(v["outcome"] == "failure" for v in got) and latched


def test_state_overtaking_samples_lands_exactly(data_dir, cores):
    """The state message arrives after samples published after it (as many as the default
    reorder_samples allows): still exact."""
    trial = load_trial(data_dir / "SIM_HIRO_ONE_SA_SUCCESS" / "20160911-2207-SideApproach-S")
    seg, comp, mon = cores
    seg.set_trial_name(trial.id)
    states = dict((t, n) for n, t in trial.reached_states())
    delayed, verdicts = [], []
    assert seg.reorder >= 4
    for k, (t, row) in enumerate(zip(trial.t, trial.wrench)):
        if t in states:
            delayed.append((k + seg.reorder - 1, states[t], 2 * k + 1))  # overtaken by 4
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


def _monitor_inputs(trial, config):
    """The messages the monitor gets for a trial, in composer order: ("summary"|"prefix", msg)."""
    seg, comp = SegmenterCore(config), ComposerCore(config)
    seg.set_trial_name(trial.id)
    out = []

    def route(msgs):
        for m in map(wire, msgs):
            if m["kind"] == "checkpoint":
                out.append(("summary", wire(comp.checkpoint(m))))
            elif m["kind"] == "prefix":
                out.append(("prefix", wire(comp.prefix(m))))
            else:
                comp.primitive(m)

    states = dict((t, n) for n, t in trial.reached_states())
    for k, (t, row) in enumerate(zip(trial.t, trial.wrench)):
        if t in states:
            route(seg.state(states[t], 2 * k + 1))
        route(seg.wrench(round(t * 1e9), row.tolist(), 2 * k + 2))
    route(seg.state("end"))
    return out


def _judge(mon, inputs):
    got = []
    for kind, msg in inputs:
        if kind == "summary":
            v = mon.summary(msg)
            got += [v] if v else []
        else:
            got += [a for a in mon.prefix(msg)[1:] if a]
    return got


def test_monitor_keeps_each_trial_apart_when_messages_interleave(data_dir, bundle):
    """The previous trial's end summary arrives after the next trial's first prefix (two
    composers, two topics): both trials get exactly the verdicts and alarm of the in-order
    run; the late message does not restart the current trial."""
    a = load_trial(data_dir / "SIM_HIRO_ONE_SA_ERROR_CHARAC" / "XX+x0.0158-y0.0065+r0.1973")
    b = load_trial(data_dir / "SIM_HIRO_ONE_SA_ERROR_CHARAC" / "XX+x0.0074")
    ia, ib = _monitor_inputs(a, bundle.config), _monitor_inputs(b, bundle.config)
    key = lambda v: (v["trial"], v["checkpoint"], v["p_failure"], v.get("t"))  # noqa: E731
    want = [key(v) for v in _judge(MonitorCore(bundle), ia + ib)]
    assert any(v[1] == "alarm" for v in want), "no alarm: the test would compare too little"
    late = [k for k, (kind, _) in enumerate(ia) if kind == "summary"][-2:]  # last state, end
    first_b = next(k for k, (kind, _) in enumerate(ib) if kind == "prefix")
    shuffled = ([m for k, m in enumerate(ia) if k not in late] + ib[:first_b + 3]
                + [ia[k] for k in late] + ib[first_b + 3:])
    mon = MonitorCore(bundle)
    got = [key(v) for v in _judge(mon, shuffled)]
    assert sorted(got) == sorted(want)
    assert mon.trial == b.id


def test_run_ids_differ_across_segmenter_restarts(bundle):
    """A restarted segmenter numbers its runs afresh, yet (trial, run) never repeats: the
    monitor does not take the new fragment for the old run and drop its verdicts."""
    first, second = SegmenterCore(bundle.config), SegmenterCore(bundle.config)
    runs = []
    for seg in (first, second):
        seg.set_trial_name("same-trial")
        msgs = seg.state("approach", 0) + seg.wrench(10**9, [0.0] * 6, 1)
        runs += [m["run"] for m in msgs if m["kind"] == "trial_start"]
    assert len(runs) == 2 and runs[0] != runs[1]


def test_latency_stages_add_up_to_the_latency(data_dir, cores):
    """Each verdict says where its latency went: the six stages (wall stamps taken by the
    segmenter, composer and monitor) are >= 0, in order, and add up to latency_ms; an alarm
    has them too (its latency runs from the prefix's emission)."""
    from rcbht_monitor.online.messages import STAGES

    trial = load_trial(data_dir / "SIM_HIRO_ONE_SA_ERROR_CHARAC" / "XX+x0.0158-y0.0065+r0.1973")
    got = replay(trial, cores)
    assert any(v["checkpoint"] == "alarm" for v in got), "no alarm: half the check is missing"
    for v in got:
        stages = v["stages_ms"]
        assert list(stages) == list(STAGES)
        assert all(x >= 0 for x in stages.values()), stages
        assert sum(stages.values()) == pytest.approx(v["latency_ms"], abs=0.01), v


def _settled_against_scratch(trial, cfg) -> tuple[int, int]:
    """Replay a trial through the segmenter and composer cores; at each prefix and
    checkpoint assert the composer's encoding on its settled rows equals the one from
    scratch. Returns (encodings compared, rows settled summed over them)."""
    from benchmarks.offline import encodings_equal
    from rcbht_monitor.online.segmenter import segmenter_messages

    comp = ComposerCore(cfg)
    compared = settled = 0
    for m in segmenter_messages(trial, cfg, eval_period=0.5):
        if m["kind"] not in ("checkpoint", "prefix"):
            comp.primitive(m)
            continue
        comp._check(m)
        assert encodings_equal(comp._encoding(m), comp._encoding(m, settle=False)), \
            (trial.id, m["kind"], m.get("t"), m.get("checkpoint"))
        compared += 1
        settled += sum(s.n_rows for s in comp._settled.values())
    return compared, settled


def test_composer_settled_rows_change_no_layer(data_dir, bundle):
    """At every prefix and checkpoint of real trials, the composer's encoding built on its
    settled rows (settled while primitives arrive) equals the one rebuilt from scratch,
    every layer and field exactly."""
    counts = [_settled_against_scratch(load_trial(f), bundle.config)
              for f in _some_trials(data_dir, n_per=1)]
    assert sum(c for c, _ in counts) > 50 and sum(s for _, s in counts), \
        f"too little compared or settled: {counts}"


def test_composer_bench_compares_settled_and_scratch(data_dir):
    """`rcbht bench --composer`: both composer cores answer every state checkpoint, with
    equal summaries (the figures themselves are the benchmark's, not asserted)."""
    from benchmarks.offline import composer_bench

    trials = [load_trial(f) for f in _some_trials(data_dir, n_per=1)]
    out = composer_bench(trials)
    expected = sum(len(t.reached_states()) for t in trials)
    assert out["summaries_equal"] and out["state_checkpoints"] == expected
    assert set(out["checkpoint_ms"]) == {"settled", "scratch"}


def test_pattern_features_cross_once_per_trial_run(data_dir, bundle):
    """The 601 pattern numbers ride only the first checkpoint after they became final; the
    monitor fills them in for the later ones, so every failure class equals predict's."""
    trial = next(load_trial(f) for f in _some_trials(data_dir)
                 if any(v["failure_class"] and v["checkpoint"] not in ("approach", "alarm")
                        for v in bundle.predict_trial(load_trial(f), anytime=False)))
    msgs = [m for m in segmenter_messages(trial, bundle.config) if m["kind"] == "checkpoint"]
    assert [m["pattern"] is not None for m in msgs] == [True] + [False] * (len(msgs) - 1)
    comp, mon = ComposerCore(bundle.config), MonitorCore(bundle)
    online = [mon.summary(wire(comp.checkpoint(m)))["failure_class"] for m in msgs]
    offline = [v["failure_class"] for v in bundle.predict_trial(trial, anytime=False)]
    assert online == offline and online[-1]
    # a monitor that never saw the run's pattern says so, and names no class
    later = wire(ComposerCore(bundle.config).checkpoint(msgs[-1]))
    v = MonitorCore(bundle).summary(later)
    assert v["failure_class"] is None and any("pattern-missing" in f for f in v["flags"])


def _tight_gate(bundle, table, p):
    """A copy of ``bundle`` whose anytime novelty gate refuses the prefix its ungated-by-
    novelty policy would alarm at (threshold just below that row's novelty), and that
    index; None when the trial does not alarm."""
    import copy
    from dataclasses import replace

    policy = bundle.anytime.policy
    j = replace(policy, novelty_gate=None).first_alarm_table(table, p)
    if j is None:
        return None, None
    gate = policy.novelty_gate
    tight = replace(gate, threshold=gate.score(table.X[j]) - 1e-6)
    out = copy.copy(bundle)
    out.anytime = replace(bundle.anytime, policy=replace(policy, novelty_gate=tight))
    return out, j


@pytest.mark.slow
def test_online_novelty_gated_alarm_equals_offline(data_dir, bundle):
    """With a gate that refuses the prefix the alarm would fire at, the monitor alarms where
    the offline gated policy (and `rcbht predict`) does, later or never, not at that
    prefix; each p_failure update carries the novelty the gate computed (null where it
    could not alarm)."""
    from rcbht_monitor.features.prefix import prefix_table

    checked = 0
    for folder in _some_trials(data_dir, n_per=2):
        trial = load_trial(folder)
        table = prefix_table(trial, bundle.config, bundle.anytime.eval_period, cache_dir=None)
        p = [float(bundle.anytime.p_failure_rows(x)[0]) for x in table.X]
        gated, j = _tight_gate(bundle, table, p)
        if gated is None:
            continue
        cores = SegmenterCore(gated.config), ComposerCore(gated.config), MonitorCore(gated)
        updates = []
        online = replay(trial, cores, updates=updates)
        policy = gated.anytime.policy
        first = policy.first_alarm_table(table, p)
        fired = [k for k, u in enumerate(updates) if u["alarm"]]
        assert fired == ([] if first is None else [first]) and j not in fired, trial.id
        assert [fields(v) for v in online] == [fields(v) for v in gated.predict_trial(trial)]
        gate = policy.novelty_gate
        assert updates[j]["novelty"] == gate.score(table.X[j]) and gate.novel(
            updates[j]["novelty"]), trial.id
        before = [u for u, t in zip(updates, table.times) if table.contact is None or
                  t < table.contact]
        assert all(u["novelty"] is None for u in before), trial.id
        checked += 1
    assert checked, "no trial alarmed: nothing was gated"
