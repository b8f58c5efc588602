"""Shared fixtures: where the dev data and the reference outputs live (never copied here)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("RCBHT_SHARED", ROOT.parent / "shared"))
DATA = SHARED / "data" / "hiro_snap"
GOLDEN = SHARED / "golden"


def _need(path: Path, what: str) -> Path:
    if not path.is_dir():
        pytest.skip(f"{what} not found at {path} (set RCBHT_SHARED to the folder holding "
                    "data/hiro_snap and golden/)")
    return path


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The HIRO dev trials (../shared/data/hiro_snap)."""
    return _need(DATA, "the HIRO dev data")


@pytest.fixture(scope="session")
def golden_dir() -> Path:
    """The original tool's reference outputs (../shared/golden)."""
    return _need(GOLDEN, "the reference outputs")


def golden_trials() -> list[str]:
    """``DATASET/TRIAL`` of every reference trial (empty when absent: tests then skip)."""
    if not GOLDEN.is_dir():
        return []
    return sorted(f"{p.parent.name}/{p.name}" for p in GOLDEN.glob("*/*") if p.is_dir())
