"""A profile's noise floor: windows whose line fits to within it count as perfect fits."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from benchmarks.offline import encodings_equal
from rcbht_monitor.features.calibration import calibrate_trials
from rcbht_monitor.io.synthetic import piecewise_linear, synthetic_trial
from rcbht_monitor.learn.bundle import taxonomy_fingerprint
from rcbht_monitor.taxonomy import Encoder, encode, load_config, load_task
from rcbht_monitor.taxonomy import calibration as cal
from rcbht_monitor.taxonomy.config import AXES
from rcbht_monitor.taxonomy.primitives import AxisSegmenter, chunk_stats

from conftest import NOISY_TASK

ONLINE = "      Mz: [7, 4.6, 2.3, 0.1]\n"
FLOOR = "{Fx: 0.03, Fy: 0.03, Fz: 0.03, Mx: 0.003, My: 0.003, Mz: 0.003}"


def _task(tmp_path: Path, floor: str | None = FLOOR, name: str = "floor.yaml") -> Path:
    """The default task, its online profile with the noise floor ``floor`` (None: none)."""
    src = Path(load_task().path).read_text(encoding="utf-8")
    src = "".join(line for line in src.splitlines(True)
                  if not line.startswith("    noise_floor:"))
    assert ONLINE in src
    path = tmp_path / name
    path.write_text(src.replace(ONLINE, ONLINE + (f"    noise_floor: {floor}\n" if floor else "")))
    return path


def _segments(y: np.ndarray, floor: float, rate: float = 200.0) -> int:
    t = np.arange(len(y)) / rate
    seg = AxisSegmenter(5, 0.9, 1e-4, floor)
    seg.start(t[0], y[0])
    body = (len(y) - 1) // 5 * 5
    cols = [t[1:1 + body].reshape(-1, 5).T, y[1:1 + body].reshape(-1, 5).T]
    seg.push_chunks(*chunk_stats(cols[0], cols[1], np.maximum, np.minimum))
    return len(seg.segments)


def test_noise_on_a_flat_stretch_makes_no_segments_below_the_floor():
    rng = np.random.default_rng(0)
    y = 2.0 + rng.normal(0, 0.01, 2001)  # 10 s of a resting axis, 0.01 N noise per sample
    assert _segments(y, 0.0) > 100  # every few windows R² fails on the noise
    assert _segments(y, 0.03) == 0  # one open window: the line fits within the floor


def test_the_floor_keeps_the_breaks_of_a_signal_above_it(tmp_path):
    """Ramps of 20 N/s, then 1 s flat, 0.01 N noise: the ramps' boundaries stay where they
    are without a floor; the flat second is one segment instead of one per few windows."""
    t, y = piecewise_linear([1.0, 2.0, 3.0], [20.0, -20.0, 0.0], noise=0.01, seed=1)
    w = np.column_stack([y] * 6)
    plain = encode(t, w, config=load_config(None, _task(tmp_path, None, "plain.yaml")))
    floored = encode(t, w, config=load_config(None, _task(tmp_path)))
    starts = [s.t_start for s in plain.axes["Fx"].segments]
    assert len(starts) > 10 and starts[:3] == pytest.approx([0.0, 1.25, 2.45])
    assert [s.t_start for s in floored.axes["Fx"].segments] == starts[:3]


def test_a_floor_far_below_the_cutoff_changes_nothing(tmp_path):
    t, y = piecewise_linear([1.0, 2.0], [3.0, -1.0], noise=0.02, seed=2)
    w = np.column_stack([y] * 6)
    plain = encode(t, w, config=load_config(None, _task(tmp_path, None, "plain.yaml")))
    zero = encode(t, w, config=load_config(None, _task(tmp_path, "{Fx: 1.0e-12}", "0.yaml")))
    assert encodings_equal(plain, zero)  # a floor far below the cut-off changes nothing
    floored = encode(t, w, config=load_config(None, _task(tmp_path)))
    assert len(floored.axes["Fx"].segments) < len(plain.axes["Fx"].segments)


def test_online_equals_offline_with_a_floor(tmp_path):
    cfg = load_config(None, _task(tmp_path))
    t, y = piecewise_linear([1.0, 2.0, 3.5], [10.0, 0.0, -4.0], noise=0.02, seed=3)
    w = np.column_stack([y, 0.5 * y, -y, 0.01 * y, 0.02 * y, -0.01 * y])
    one = Encoder(cfg)
    for ti, row in zip(t, w):
        one.push(ti, row)
    assert encodings_equal(one.finish(), encode(t, w, config=cfg))


def test_the_floor_is_checked_and_fingerprinted(tmp_path):
    cfg = load_config(None, _task(tmp_path))
    assert cfg.profile.noise_floor == {**dict.fromkeys(AXES[:3], 0.03),
                                       **dict.fromkeys(AXES[3:], 0.003)}
    plain = load_config(None, _task(tmp_path, None, "plain.yaml"))
    assert taxonomy_fingerprint(cfg) != taxonomy_fingerprint(plain)
    empty = load_config(None, _task(tmp_path, "{}", "empty.yaml"))
    assert empty.profile.noise_floor is None
    assert taxonomy_fingerprint(empty) == taxonomy_fingerprint(plain)
    for bad, error in (("{Fx: -1}", "noise_floor must map axes to positive"),
                       ("{Fx: .nan}", "positive"), ("{Tx: 0.1}", "noise_floor for unknown axes")):
        with pytest.raises(ValueError, match=error):
            load_config(None, _task(tmp_path, bad, f"bad{len(bad)}.yaml"))


def test_a_calibrated_task_keeps_the_sensors_floor(tmp_path):
    task = load_task(_task(tmp_path))
    cfg = load_config(None, task)
    got, _ = calibrate_trials([synthetic_trial("success", seed) for seed in range(6)], cfg)
    assert got.noise_floor == cfg.profile.noise_floor
    out = tmp_path / "calibrated.yaml"
    cal.write_calibrated_task(out, task, got, "floor.yaml", "6 success trials")
    assert load_config(None, load_task(out)).profile.noise_floor == cfg.profile.noise_floor


def test_the_noisy_hiro_task_is_hiro_snap_with_a_floor():
    """config/tasks/hiro_snap_noisy.yaml: hiro_snap's states, period, topics and online
    thresholds, its own name and a noise floor on every axis."""
    hiro, noisy = load_task(), load_task(NOISY_TASK)
    for field in ("states", "end_states", "sample_period", "topics", "idle_timeout",
                  "contact_force"):
        assert getattr(noisy, field) == getattr(hiro, field), field
    assert noisy.name == "hiro_snap_noisy" != hiro.name
    cfg, online = load_config(None, noisy), load_config("online")
    assert cfg.profile.thresholds == online.profile.thresholds
    assert set(cfg.profile.noise_floor) == set(AXES)
    assert cfg.profile.noise_floor != online.profile.noise_floor
