"""Back-to-back trials through the cores: verdict counts, memory, the same trial twice,
many repeated states."""

from __future__ import annotations

import gc
import math
import tracemalloc
from collections import defaultdict

import pytest

from rcbht_monitor.io.trials import load_trial

from helpers.chain import KEYS, SIM_S, Chain, deliver, offline, publish

SOAK = {"SIM_HIRO_ONE_SA_SUCCESS": 3, "SIM_HIRO_ONE_SA_ERROR_CHARAC": 4,
        "REAL_HIRO_ONE_SA_SUCCESS": 2, "REAL_HIRO_ONE_SA_ERROR_CHARAC": 1}


@pytest.mark.slow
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
