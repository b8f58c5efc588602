"""benchmarks/learning_curve.py --quick runs end to end on a few trials and prints its
tables, the success-only target line and writes its figure."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from conftest import ROOT

pytestmark = pytest.mark.slow  # make test-fast leaves it to make test


def test_learning_curve_quick_on_the_synthetic_task(tmp_path):
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "learning_curve.py"),
                          "--quick", "--no-dev", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "### synthetic press_fit_demo" in res.stdout
    got = json.loads((tmp_path / "learning_curve.json").read_text())
    cells = got["synthetic press_fit_demo"]["cells"]
    assert set(cells) == {"5x0", "5x2", "10x0", "10x2"}
    for c in cells.values():  # every held-out trial decided, each cell trained as asked
        assert c["successes"] > 0 and c["failures"] > 0
        assert c["failures_mean"] == c["failures_asked"]
        assert 0 <= c["alarmed_share"] <= 1 and 0 <= c["false_alarm_rate"] <= 1
    assert (tmp_path / "learning_curve.png").stat().st_size > 0


def test_learning_curve_quick_on_dev_trials(data_dir, tmp_path):
    """The SIM successes and 12 failures (linked, not copied): both sessions of 13 and 16
    successes are held out in turn, every held-out success and untrained failure decided."""
    data = tmp_path / "data"
    for ds, keep in (("SIM_HIRO_ONE_SA_SUCCESS", None), ("SIM_HIRO_ONE_SA_ERROR_CHARAC", 12)):
        (data / ds).mkdir(parents=True)
        for trial in sorted(p for p in (data_dir / ds).iterdir() if p.is_dir())[:keep]:
            (data / ds / trial.name).symlink_to(trial)
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "learning_curve.py"),
                          str(data), "--quick", "--no-synthetic", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "target: 20 successes" not in res.stdout  # --quick has no 20-success cell
    got = json.loads((tmp_path / "learning_curve.json").read_text())["HIRO dev data (SIM)"]
    assert got["folds"] == ["SIM:20160729-2221", "SIM:20160911-2039"]
    for key, c in got["cells"].items():
        assert c["successes"] == 2 * (13 + 16), key  # 2 seeds, each session held out once
        assert c["failures"] == 2 * 2 * (12 - c["failures_asked"]), key
