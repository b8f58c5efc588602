"""Fuzzed event sequences through the cores against a model of the expected verdicts."""

from __future__ import annotations

import math
import types
from contextlib import contextmanager

from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import rcbht_monitor.online.segmenter as online
from rcbht_monitor.taxonomy.encoder import MAX_ABS

from helpers.chain import Chain, incomplete, time_module

_NAMES = ["approach", "rotation", "insertion", "mating", "end", "idle", " Rotation ",
          "INSERTION", "wobble", ""]


_VALUE = st.one_of(st.floats(-60, 60, allow_nan=False), st.just(math.nan), st.just(math.inf),
                   st.just(-math.inf), st.sampled_from([1e30, -1e30, 1e6, 0.0]))


# steps between stamps (ns): a sample of the task's period (5 ms) barely after the last one,
# the same stamp, backwards, a second's gap, stamp jumps of an hour back and forth and of a
# day forward; never two accepted samples in one period (those become one sample at the
# period: test_resample), so every accepted sample is encoded
_HOUR = 3_600_000_000_000
_STEP = st.sampled_from([5_000_000] * 12 + [5_000_001, 0, -5_000_000, -1_000_000_000,
                                            1_000_000_000, _HOUR, -_HOUR, 24 * _HOUR])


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
    online.time = time_module(lambda: clk.now)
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
    n_samples equals an independent count of the samples the trial accepted so far, but for
    the one still in the resampler's open period (all of them at the end), and a trial with a
    rejected sample never gets a complete verdict."""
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
                elif m["kind"] == "checkpoint":  # the open period's sample may not be in yet
                    assert model.count - 1 <= m["n_samples"] <= model.count, (
                        m["checkpoint"], m["n_samples"], model.count)
                    if model.rejected:
                        assert incomplete(m["flags"]), m["flags"]
            if ev[0] == "w":
                model.sample(stamp, ev[2])
        out = chain.end("fuzz done")
        for m in out:  # the last sample flushed may close a state before the final two
            if m["kind"] == "checkpoint":
                low = model.count if m["final"] else model.count - 1
                assert low <= m["n_samples"] <= model.count, (m["checkpoint"], model.count)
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
    trial, and every sample delivered is taken (into a sample at the task's period) or
    counted as rejected."""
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
    assert chain.seg.accepted + chain.seg.rejected == delivered  # no sample lost
    assert ended <= chain.seg.accepted  # samples of one period become one
    assert not chain.seg.queue and not chain.seg.pending
    event(f"verdicts={min(len(chain.verdicts), 10)} known={bool(chain.known)}")
