"""Linters run as tests (ament style): ruff over the package, tests, scripts, launch files and
benchmarks."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from conftest import ROOT


def test_ruff_clean():
    ruff = shutil.which("ruff") or str(ROOT / ".venv" / "bin" / "ruff")
    if not shutil.which(ruff):
        pytest.skip("ruff is not installed (pip install .[test])")
    paths = [p for p in ("rcbht_monitor", "test", "scripts", "launch", "benchmarks")
             if (ROOT / p).exists()]
    res = subprocess.run([ruff, "check", *paths], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


def test_package_imports_without_ros():
    code = ("import sys; import rcbht_monitor.taxonomy, rcbht_monitor.io.trials; "
            "import rcbht_monitor.cli; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py')]; "
            "sys.exit(1 if bad else 0)")
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0
