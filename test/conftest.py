"""Shared fixtures: where the dev data and the reference outputs live (never copied here)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("RCBHT_SHARED", ROOT.parent / "shared"))
DATA = SHARED / "data" / "hiro_snap"
GOLDEN = SHARED / "golden"
NOISY_TASK = ROOT / "config" / "tasks" / "hiro_snap_noisy.yaml"  # hiro_snap with a noise floor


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


# ------------------------------------------------------------------------------- ROS 2
import itertools  # noqa: E402
import time  # noqa: E402

_domains = itertools.count(1)
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_LOG_DIR", str(Path(os.environ.get("TMPDIR", "/tmp")) / "rcbht_ros_log"))


def next_domain() -> int:
    """A ROS domain id per test (110..209), distinct per xdist worker."""
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:] or 0)
    return 110 + (worker * 37 + os.getpid() + next(_domains)) % 100


@pytest.fixture
def ros():
    """rclpy on a private context and domain, a single-threaded executor, clean teardown."""
    rclpy = pytest.importorskip("rclpy", reason="rclpy is not installed (pip install .[ros])")
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    ctx = Context()
    domain = next_domain()
    rclpy.init(context=ctx, domain_id=domain)
    ex = SingleThreadedExecutor(context=ctx)
    nodes = []

    class Ros:
        context, executor, domain_id = ctx, ex, domain

        def add(self, *new):
            for node in new:
                nodes.append(node)
                ex.add_node(node)
            return new[0] if len(new) == 1 else new

        def spin_until(self, pred, timeout=30.0):
            end = time.monotonic() + timeout
            while not pred():
                if time.monotonic() > end:
                    return False
                ex.spin_once(timeout_sec=0.02)
            return True

    yield Ros()
    from rcbht_monitor.nodes.spinning import teardown

    teardown(ex, nodes, ctx)


# -------------------------------------------------------------------------- trained models

@pytest.fixture(scope="session")
def small_set(data_dir):
    """A few trials of each dev dataset, encoded once (online profile)."""
    from rcbht_monitor.features.checkpoints import encode_trials
    from rcbht_monitor.io.trials import find_trials
    from rcbht_monitor.taxonomy import load_config

    folders = []
    for ds, n in (("SIM_HIRO_ONE_SA_SUCCESS", 8), ("SIM_HIRO_ONE_SA_ERROR_CHARAC", 24),
                  ("REAL_HIRO_ONE_SA_SUCCESS", 4), ("REAL_HIRO_ONE_SA_ERROR_CHARAC", 4)):
        found, _ = find_trials(data_dir / ds)
        folders += found[:: max(1, len(found) // n)][:n]
    return encode_trials(folders, load_config("online"))


@pytest.fixture(scope="session")
def all_encoded(data_dir):
    """Every dev trial, encoded once with its anytime prefixes (online profile)."""
    from rcbht_monitor.features.checkpoints import encode_trials
    from rcbht_monitor.features.stream import EVAL_PERIOD
    from rcbht_monitor.taxonomy import load_config

    return encode_trials([data_dir], load_config("online"), report=lambda w: None,
                         period=EVAL_PERIOD, n_jobs=2)


@pytest.fixture(scope="session")
def bundle():
    """The shipped model bundle."""
    from rcbht_monitor.learn.bundle import load_bundle

    return load_bundle()


@pytest.fixture
def clock(monkeypatch):
    """A manual wall clock for the cores (``time.monotonic`` of rcbht_monitor.online.segmenter
    and .writers)."""
    import rcbht_monitor.online.segmenter as segmenter
    import rcbht_monitor.online.writers as writers

    from helpers.chain import time_module

    class Clock:
        now = 1000.0

        def monotonic(self) -> float:
            return self.now

        def advance(self, dt: float) -> None:
            self.now += dt

    clk = Clock()
    monkeypatch.setattr(segmenter, "time", time_module(clk.monotonic))
    monkeypatch.setattr(writers, "time", time_module(clk.monotonic))
    return clk


# ------------------------------------------------------------------------------- markers
def pytest_collection_modifyitems(config, items):
    """A test over DDS (the ``ros`` fixture, or a file of test/nodes/) is marked ``ros``, so
    ``make test-fast`` (``-m "not ros and not slow"``) leaves it to ``make test``."""
    nodes = ROOT / "test" / "nodes"
    for item in items:
        if "ros" in getattr(item, "fixturenames", ()) or nodes in Path(item.fspath).parents:
            item.add_marker(pytest.mark.ros)
