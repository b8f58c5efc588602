"""benchmarks/rates.py and benchmarks/slow_sensor.py in their quick modes on a few dev trials:
a 100 Hz sensor under the shipped (5 ms) model is flagged sparse-samples at every checkpoint
and gets no confident verdict, the online cores agree with `rcbht predict`; the 10 ms task
on 100 Hz trials gets its out-of-fold figures."""

from __future__ import annotations

import pytest

from benchmarks import rates, slow_sensor

pytestmark = pytest.mark.slow  # about 10 s: make test-fast leaves it to make test


def _row(out: str, rate: str) -> list[str]:
    return next(line.split() for line in out.splitlines() if line.split()[:1] == [rate])


def test_rates_at_100_hz_flags_every_checkpoint(data_dir, capsys):
    assert rates.main([str(data_dir), "--per-dataset", "1", "--rates", "100", "1000",
                       "--seeds", "0", "--no-clean", "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert "online != offline: 0 verdicts" in out
    slow, fast = _row(out, "100"), _row(out, "1000")
    # rate noise seed checkpoints p-side outcome opposite novelty sparse% confident differ
    # alarm-differs vs-twin twins: at 100 Hz no verdict may alarm, so every trial alarmed at
    # 200 Hz differs; a slower sensor has no noise twin (no equal-noise 200 Hz reference)
    assert int(slow[3]) > 0 and float(slow[8]) == 100.0 and slow[9:11] == ["0", "0"]
    assert int(slow[11]) > 0 and slow[12:14] == ["-", "-"]
    assert 0 <= float(fast[12]) <= 100 and 0 <= float(fast[13]) <= 100
    assert "1000 Hz vs its noise twin" in out
    assert float(fast[8]) == 0.0 and int(fast[9]) > 0
    assert int(fast[7]) <= int(fast[3]) - round(float(fast[5]) * int(fast[3]) / 100)


def test_slow_sensor_quick(data_dir, capsys):
    assert slow_sensor.main([str(data_dir), "--quick"]) == 0
    out = capsys.readouterr().out
    assert "200 Hz, 5 ms task" in out and "100 Hz noisy, 10 ms" in out


def test_the_10_ms_task_file(tmp_path):
    from rcbht_monitor.taxonomy.config import load_config

    cfg = load_config(task=slow_sensor.task_file(0.01, tmp_path))
    assert cfg.task.sample_period == 0.01 and cfg.task.states == load_config().task.states
