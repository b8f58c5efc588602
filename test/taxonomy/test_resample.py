"""The resampler: a stream at the task's period passes unchanged; faster streams become the
mean of each period's samples; gaps, bursts, slow sensors and state breaks as documented."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rcbht_monitor.io.synthetic import at_rate, noise_twin, synthetic_trial
from rcbht_monitor.io.trials import at_period
from rcbht_monitor.taxonomy.encoder import EncoderInputError
from rcbht_monitor.taxonomy.resample import Resampler

P = 5_000_000  # ns: the HIRO task's 5 ms


def run(stamps, rows, breaks=()) -> list[tuple[int, list[float]]]:
    rs = Resampler(P)
    out = []
    for k, (s, y) in enumerate(zip(stamps, rows)):
        if k in breaks:
            out += rs.break_bin()
        out += rs.push(int(s), y)
    return out + rs.flush()


@given(jitter=st.lists(st.integers(-P // 4 + 1, P // 4 - 1), min_size=1, max_size=60),
       t0=st.integers(0, 10**12), values=st.floats(-50, 50))
def test_a_stream_at_the_period_passes_unchanged(jitter, t0, values):
    """Jitter below half a period (relative to the first sample): stamps and values as
    they came, the sign of a zero included."""
    stamps = [t0 + k * P + (j - jitter[0]) for k, j in enumerate(jitter)]
    rows = [[values + k, -k * 0.5, 0.0, -0.0, 1e-3, values] for k in range(len(stamps))]
    out = run(stamps, rows)
    assert [s for s, _ in out] == stamps
    assert all(np.array_equal(np.array(y), np.array(r)) and
               np.array_equal(np.signbit(y), np.signbit(r)) for (_, y), r in zip(out, rows))


def test_faster_samples_become_the_mean_of_each_period():
    stamps = [k * 1_000_000 for k in range(12)]  # 1 kHz: bins of 3, 5, 4 samples
    rows = [[float(k)] * 6 for k in range(12)]
    out = run(stamps, rows)
    assert [s for s, _ in out] == [1_000_000, 5_000_000, 9_500_000]
    assert [y[0] for _, y in out] == [1.0, 5.0, 9.5]


def test_gaps_bursts_and_slow_sensors():
    rs = Resampler(P)
    assert rs.push(0, [1.0] * 6) == []
    assert rs.push(3 * P, [2.0] * 6) == [(0, [1.0] * 6)]  # two empty bins: nothing for them
    assert rs.gaps == 1
    for k in range(1, 50):  # a burst of 50 samples inside one bin
        assert rs.push(3 * P + k, [2.0 + k] * 6) == []
    (stamp, y), = rs.flush()
    assert stamp == 3 * P + sum(range(50)) // 50 and y[0] == pytest.approx(2.0 + 24.5)
    slow = run([k * 3 * P for k in range(5)], [[float(k)] * 6 for k in range(5)])
    assert [s for s, _ in slow] == [k * 3 * P for k in range(5)]  # 66 Hz: unchanged


def test_a_state_break_closes_the_bin_and_its_rest_joins_the_next():
    """1 kHz, bins 0-2, 3-7, 8-12 ms; a state starts at 4 ms: 3 ms closes the old state's
    last bin, 4-7 ms join the next bin (the new state's first), so 0-12 ms are still three
    samples, as at the period."""
    stamps = [k * 1_000_000 for k in range(13)]
    rows = [[float(k)] * 6 for k in range(13)]
    out = run(stamps, rows, breaks={4})
    assert [s for s, _ in out] == [1_000_000, 3_000_000, 8_000_000]
    assert [y[0] for _, y in out] == [1.0, 3.0, 8.0]
    assert len(run(stamps, rows)) == 3
    at_period_rate = run([k * P for k in range(6)], [[float(k)] * 6 for k in range(6)],
                         breaks={2, 3})
    assert [s for s, _ in at_period_rate] == [k * P for k in range(6)]  # nothing merged
    twice = run(stamps, rows, breaks={4, 5})  # two states inside one bin: no wider bin
    assert [s for s, _ in twice] == [1_000_000, 3_000_000, 4_000_000, 8_500_000]


@pytest.mark.parametrize("stamp, value, why", [(0, 1.0, "does not increase"),
                                               (P, float("nan"), "non-finite"),
                                               (P, 1e7, "out of range")])
def test_refused_samples_touch_no_bin(stamp, value, why):
    rs = Resampler(P)
    rs.push(0, [0.0] * 6)
    with pytest.raises(EncoderInputError, match=why):
        rs.push(stamp, [value] * 6)
    assert rs.count == 1 and rs.flush() == [(0, [0.0] * 6)]


def test_offline_at_period_matches_the_stream_and_breaks_at_states():
    trial = at_rate(synthetic_trial("success", seed=3), 1000.0, seed=1)
    down = at_period(trial, 0.005)
    breaks = {int(np.searchsorted(trial.t, v)) for _, v in trial.reached_states()}
    want = run(np.round(trial.t * 1e9).astype(np.int64), trial.wrench.tolist(), breaks)
    assert np.array_equal(down.t, np.array([s for s, _ in want]) / 1e9)
    assert np.array_equal(down.wrench, np.array([y for _, y in want]))
    assert 1900 < len(down.t) < 2100  # ~10 s at 200 Hz
    assert [n for n, _ in down.reached_states()] == [n for n, _ in trial.reached_states()]
    assert at_period(down, 0.005) is down  # once only: its bins are irregular
    hiro = synthetic_trial("success", seed=3)
    same = at_period(hiro, 0.005)  # already at the period: the same samples
    assert same.t is hiro.t and same.wrench is hiro.wrench and same.period == 0.005


@pytest.mark.parametrize("rate", [1000.0, 500.0])
def test_a_faster_sensor_keeps_the_sample_count_at_every_state(rate):
    """Brought to the period, a faster sensor's trial has the samples of the trial at the
    period, and each state starts within one sample of where it does there: a state change
    adds no sample (which would shift every later growing window)."""
    hiro = synthetic_trial("success", seed=3)
    down = at_period(at_rate(hiro, rate, seed=1), 0.005)
    assert len(down.t) == len(hiro.t)
    starts = [int(np.searchsorted(t.t, v)) for t in (hiro, down) for _, v in t.reached_states()]
    n = len(hiro.reached_states())
    assert n == 4 and all(abs(a - b) <= 1 for a, b in zip(starts[:n], starts[n:]))


@pytest.mark.parametrize("rate", [1000.0, 500.0])
def test_a_noise_twin_has_the_noise_a_faster_sensor_keeps_at_the_period(rate):
    """The noise twin (benchmarks/rates.py's equal-noise reference) is the trial at its own
    samples with the noise per sample that the faster sensor's trial has once brought to the
    period; a sensor slower than the trial has no twin."""
    hiro = synthetic_trial("success", seed=3)
    noisy = at_period(at_rate(hiro, rate, seed=1), 0.005)
    clean = at_period(at_rate(hiro, rate, seed=1, force_noise=0.0, moment_noise=0.0), 0.005)
    twin = noise_twin(hiro, rate, seed=2)
    assert np.array_equal(twin.t, hiro.t) and twin.state_entries == hiro.state_entries
    np.testing.assert_allclose((twin.wrench - hiro.wrench).std(axis=0),
                               (noisy.wrench - clean.wrench).std(axis=0), rtol=0.1)
    with pytest.raises(ValueError, match="at least the trial's own 200 Hz"):
        noise_twin(hiro, 100.0)
