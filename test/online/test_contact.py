"""First contact, streaming: the segmenter's detector finds, on real dev trials and on a 1 kHz
recording of one, exactly the contact the offline prefix tables gate the anytime alarm on."""

from __future__ import annotations

import numpy as np
import pytest

from rcbht_monitor.features import prefix as px
from rcbht_monitor.online.segmenter import segmenter_messages
from rcbht_monitor.taxonomy import load_config

from helpers.trials import pick

SIM_S = "SIM_HIRO_ONE_SA_SUCCESS"
SIM_F = "SIM_HIRO_ONE_SA_ERROR_CHARAC"
REAL_S = "REAL_HIRO_ONE_SA_SUCCESS"
REAL_F = "REAL_HIRO_ONE_SA_ERROR_CHARAC"


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _vectorised_contact(trial, threshold: float) -> float | None:
    """The first-contact rule written as whole-trial array operations (its definition
    before the streaming detector; features.prefix.contact_deviation)."""
    t, dev = trial.t, px.contact_deviation(trial)
    hit = (dev > threshold) & (t >= float(t[0]) + px.WARMUP)
    return float(t[int(np.argmax(hit))]) if hit.any() else None


def _prefix_contacts(trial, cfg) -> list[tuple[float, float | None]]:
    """``(grid time, contact)`` of every prefix message the segmenter core sends."""
    msgs = segmenter_messages(trial, cfg, eval_period=0.1)
    return [(m["t"], m["contact"]) for m in msgs if m["kind"] == "prefix"]


def _check_stream(trial, cfg) -> tuple[float | None, bool]:
    """The segmenter's prefix messages carry the offline contact (message time) from the
    first grid time at or after it on, and None before; returns the offline contact and
    whether a prefix message carried it (not when the trial ends within a grid period)."""
    offline = px.trial_contact(trial, cfg)
    rows = _prefix_contacts(trial, cfg)
    assert rows, trial.id
    t0 = float(trial.t[0])  # message time counts from the first sample the segmenter took
    for g, c in rows:
        if offline is None or _ns(g) < _ns(offline - t0):
            assert c is None, (trial.id, g)
        else:
            assert c is not None and _ns(c) == _ns(offline) - _ns(t0), (trial.id, g, c)
    return offline, any(c is not None for _, c in rows)


def test_streaming_contact_equals_first_contact_on_dev_trials(data_dir):
    cfg = load_config("online")
    trials = (pick(data_dir, SIM_S, 4) + pick(data_dir, SIM_F, 8) + pick(data_dir, REAL_S, 3)
              + pick(data_dir, REAL_F, 3))
    carried = 0
    for trial in trials:
        offline, seen = _check_stream(trial, cfg)
        assert offline == _vectorised_contact(trial, cfg.task.contact_force), trial.id
        assert offline == px.first_contact(trial), trial.id  # at the period already
        carried += seen
    assert carried >= len(trials) // 2  # the comparison is not vacuous


@pytest.mark.parametrize("rate", [1000.0])
def test_streaming_contact_equals_first_contact_at_1khz(data_dir, rate):
    """A 1 kHz recording (interpolated, noise added): the segmenter bins it to the task's
    period and finds the contact the offline path finds on the trial brought to the period."""
    from rcbht_monitor.io.synthetic import at_rate

    cfg = load_config("online")
    base = pick(data_dir, SIM_S, 2)[1]
    trial = at_rate(base, rate, seed=3)
    offline, seen = _check_stream(trial, cfg)
    assert offline is not None and seen
    assert abs(offline - px.trial_contact(base, cfg)) < 0.05  # the same physical contact


def test_detector_is_causal_and_needs_the_warmup():
    det = px.ContactDetector(threshold=2.0, period=0.005)
    t = np.arange(300) * 0.005
    f = np.where(t >= 0.3, 10.0, 1.0)  # a step at 0.3 s: inside the warm-up
    got = [det.push(float(tk), [float(fk), 0.0, 0.0]) for tk, fk in zip(t, f)]
    first = next(k for k, c in enumerate(got) if c is not None)
    # the level is the median of the first 0.5 s (1.0: more samples before the step), the
    # test starts at 0.5 s, so the contact is the first sample at or after the warm-up
    assert t[first] == pytest.approx(0.5) and got[-1] == got[first]
    with pytest.raises(ValueError, match="warm-up"):
        px.ContactDetector(base=0.6, warmup=0.5)
