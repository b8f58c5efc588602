"""The mypyc-compiled taxonomy layers (``taxonomy/compiled.py``) give what their Python
sources give, and run only while built from the sources as they are."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from importlib.machinery import EXTENSION_SUFFIXES
from pathlib import Path

import pytest

import rcbht_monitor.taxonomy as taxonomy
from rcbht_monitor.taxonomy import compiled

from conftest import DATA, NOISY_TASK

FOLDER = Path(taxonomy.__file__).parent
# every layer and the state summary of every checkpoint of some trials, as one digest
DIGEST = r"""
import hashlib, json, sys, warnings
from rcbht_monitor.features.checkpoints import trial_checkpoints
from rcbht_monitor.features.counts import summarise
from rcbht_monitor.io.serialize import encoding_dict
from rcbht_monitor.io.synthetic import synthetic_trial
from rcbht_monitor.taxonomy import COMPILED, load_config
from rcbht_monitor.io.trials import load_trial

warnings.simplefilter("ignore")
trials = [synthetic_trial(kind, seed) for kind in ("success", "failure") for seed in range(3)]
trials += [load_trial(p) for p in sys.argv[2:]]
h = hashlib.sha256()
for cfg in (load_config("online"), load_config(None, sys.argv[1])):  # without, with a floor
    for tr in trials:
        for cp in trial_checkpoints(tr, cfg):
            h.update(json.dumps([encoding_dict(cp.encoding), summarise(cp.encoding)],
                                sort_keys=True).encode())
print(json.dumps({"compiled": COMPILED, "digest": h.hexdigest()}))
"""


def _digest(pure: bool, trials: list[str]) -> dict:
    env = dict(os.environ, RCBHT_PURE="1" if pure else "0")
    out = subprocess.run([sys.executable, "-c", DIGEST, str(NOISY_TASK), *trials], env=env,
                         check=True, capture_output=True, text=True, timeout=600)
    return json.loads(out.stdout)


def _dev_trials(per_dataset: int = 4) -> list[str]:
    if not DATA.is_dir():
        return []  # the synthetic trials only
    from rcbht_monitor.io.trials import find_trials

    out = []
    for ds in sorted(p for p in DATA.iterdir() if p.is_dir()):
        found, _ = find_trials(ds)
        out += [str(p) for p in found[:: max(1, len(found) // per_dataset)][:per_dataset]]
    return out


@pytest.mark.slow
def test_compiled_layers_equal_their_sources():
    """Every layer and summary of synthetic trials (and dev trials where the data is) is the
    same from the compiled modules and from the sources."""
    if not taxonomy.COMPILED:
        pytest.skip("the taxonomy is not compiled here (RCBHT_COMPILE=0, RCBHT_PURE or no "
                    "mypyc at install): only the sources run")
    trials = _dev_trials()
    built, sources = _digest(False, trials), _digest(True, trials)
    assert built["compiled"] and not sources["compiled"]
    assert built["digest"] == sources["digest"]


def test_compiled_modules_are_the_ones_imported():
    if not taxonomy.COMPILED:
        pytest.skip("the taxonomy is not compiled here")
    for m in compiled.COMPILED:
        module = importlib.import_module(f"rcbht_monitor.taxonomy.{m}")
        assert module.__file__.endswith(tuple(EXTENSION_SUFFIXES)), module.__file__


def _fake_build(folder: Path) -> None:
    for m in compiled.COMPILED:
        (folder / f"{m}.py").write_text(f"NAME = {m!r}\n")
        (folder / f"{m}{EXTENSION_SUFFIXES[0]}").write_bytes(b"")
    (folder / compiled.BUILT_FROM).write_text(json.dumps(compiled.source_digests(folder)))


def test_sources_run_when_edited_since_the_build_or_asked(tmp_path, monkeypatch):
    monkeypatch.delenv("RCBHT_PURE", raising=False)
    assert compiled.why_sources(tmp_path) is None  # nothing compiled: plain imports
    _fake_build(tmp_path)
    assert compiled.why_sources(tmp_path) is None  # built from these very sources
    monkeypatch.setenv("RCBHT_PURE", "1")
    assert "RCBHT_PURE" in compiled.why_sources(tmp_path)
    monkeypatch.delenv("RCBHT_PURE")
    (tmp_path / "composites.py").write_text("NAME = 'edited'\n")
    assert "composites" in compiled.why_sources(tmp_path)
    _fake_build(tmp_path)
    (tmp_path / compiled.BUILT_FROM).unlink()
    assert "missing" in compiled.why_sources(tmp_path)


def test_stale_build_loads_every_module_from_its_source(tmp_path, monkeypatch):
    monkeypatch.delenv("RCBHT_PURE", raising=False)
    _fake_build(tmp_path)
    (tmp_path / "hlb.py").write_text("NAME = 'edited'\n")
    name = "fake_taxonomy_pkg"
    for m in compiled.COMPILED:
        monkeypatch.delitem(sys.modules, f"{name}.{m}", raising=False)
    with pytest.warns(UserWarning, match="running the Python sources"):
        assert compiled.select(name, tmp_path) is False
    assert sys.modules[f"{name}.hlb"].NAME == "edited"
    assert sys.modules[f"{name}.ieee"].__file__.endswith("ieee.py")
    for m in compiled.COMPILED:
        monkeypatch.delitem(sys.modules, f"{name}.{m}")
