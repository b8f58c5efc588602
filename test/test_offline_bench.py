"""benchmarks/offline.py (``make bench``) runs in each of its modes, on a few dev trials, and
its checks hold: online == offline, settled summaries == from scratch, a state-path figure per
state verdict."""

from __future__ import annotations

import json

import pytest

from benchmarks.offline import main

pytestmark = pytest.mark.slow  # make test-fast leaves it to make test


def _run(capsys, *args: str) -> tuple[int, dict]:
    code = main([*args])
    return code, json.loads(capsys.readouterr().out)


def test_encoding_mode(data_dir, capsys):
    code, report = _run(capsys, str(data_dir), "--limit", "2", "--repeat", "1", "--quiet")
    assert code == 0 and report["online_equals_offline"] is True


def test_composer_mode(data_dir, capsys):
    code, report = _run(capsys, str(data_dir), "--limit", "2", "--composer")
    assert code == 0 and report["summaries_equal"] is True
    assert report["state_checkpoints"] > 0


def test_state_path_mode(data_dir, capsys):
    code, report = _run(capsys, str(data_dir / "SIM_HIRO_ONE_SA_SUCCESS"), "--limit", "2",
                        "--state-path")
    assert code == 0 and report["state_verdicts"] == 2 * 3  # three states closed per trial
    ms = report["compute_ms"]
    assert set(ms) == {"segmenter", "composer", "monitor", "total"}
    assert ms["total"]["max"] >= max(ms[k]["max"] for k in ("segmenter", "composer", "monitor"))
    assert all(0 < v["p50"] <= v["p99"] <= v["max"] for v in ms.values())


def test_unknown_profile_is_refused(data_dir, capsys):
    with pytest.raises(SystemExit):
        main([str(data_dir), "--profile", "no-such-profile"])
    assert "invalid choice" in capsys.readouterr().err
