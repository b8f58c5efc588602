"""The shipped default bundle loads, and `make model` regenerates it bit for bit."""

from __future__ import annotations

import subprocess
import sys

from rcbht_monitor.model import default_model_path, load_bundle


def test_default_bundle_loads_and_describes_itself():
    bundle = load_bundle()
    assert bundle.path == str(default_model_path())
    assert bundle.profile == "online"
    assert bundle.meta["training"]["trials"] == 374
    assert bundle.meta["training"]["seed"] == 0


def test_default_bundle_regenerates_bit_for_bit(data_dir, tmp_path):
    # a fresh process, as `make model` runs it (pickle bytes depend on object identities, so
    # a process that already loaded a bundle may write the same models differently)
    out = tmp_path / "again.joblib"
    cmd = [sys.executable, "-m", "rcbht_monitor.cli", "train", str(data_dir), "-o", str(out),
           "--seed", "0", "--quiet"]
    subprocess.run(cmd, check=True, capture_output=True)
    assert out.read_bytes() == default_model_path().read_bytes(), (
        "the shipped bundle is stale: run `make model` and commit rcbht_monitor/data/")
