"""Taxonomy constants (``config/taxonomy.yaml``, the same for every task) and a task's
threshold profile, states and sample period (its task file, :mod:`.task`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from .task import Task, TaskError, load_task

AXES: tuple[str, ...] = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")


@dataclass(frozen=True)
class DomainSwitch:
    """The original's data-dependent moment scaling (reference profile only)."""

    axes: tuple[str, ...]
    below: float
    scale: float
    order_statistic: int = 4
    margins: tuple[float, float] = (1.02, 0.98)


@dataclass(frozen=True)
class Profile:
    """Gradient thresholds ``(pimp, bpos, mpos, spos)`` per axis, optionally data-scaled, and
    optionally the segmenter's sum-of-squares cut-off per axis (None: the taxonomy's
    ``primitives.ss_cutoff`` for every axis; a calibrated profile scales it with the axis)."""

    name: str
    thresholds: dict[str, tuple[float, float, float, float]]
    domain_switch: DomainSwitch | None = None
    description: str = ""
    ss_cutoff: dict[str, float] | None = None
    noise_floor: dict[str, float] | None = None

    @property
    def causal(self) -> bool:
        """True when labels never depend on samples after the labelled one."""
        return self.domain_switch is None


@dataclass(frozen=True)
class TaxonomyConfig:
    """Every constant of the primitive, MC and LLB layers, the active profile, and the task
    it serves (its states and sample period)."""

    profile: Profile
    axes: tuple[str, ...] = AXES
    prim: dict[str, Any] = field(default_factory=dict)
    mc: dict[str, Any] = field(default_factory=dict)
    llb: dict[str, Any] = field(default_factory=dict)
    task: Task = field(default_factory=load_task)

    @property
    def states(self) -> tuple[str, ...]:
        return self.task.states

    @property
    def window(self) -> int:
        return int(self.prim["window"])


def _default_yaml() -> Path:
    source = Path(__file__).resolve().parents[2] / "config" / "taxonomy.yaml"
    if source.is_file():
        return source
    return Path(str(resources.files("rcbht_monitor._config") / "taxonomy.yaml"))


def _profile(name: str, raw: dict[str, Any]) -> Profile:
    thresholds = {ax: tuple(float(v) for v in vals) for ax, vals in raw["thresholds"].items()}
    for ax, vals in thresholds.items():
        if len(vals) != 4 or not vals[0] > vals[1] > vals[2] > vals[3] > 0:
            raise ValueError(f"profile {name!r}, axis {ax}: thresholds must be 4 decreasing "
                             f"positive numbers (pimp, bpos, mpos, spos), got {list(vals)}")
    switch = raw.get("domain_switch")
    ds = None
    if switch:
        ds = DomainSwitch(tuple(switch["axes"]), float(switch["below"]), float(switch["scale"]),
                          int(switch.get("order_statistic", 4)),
                          tuple(float(m) for m in switch.get("margins", (1.02, 0.98))))
    return Profile(name, thresholds, ds, str(raw.get("description", "")).strip(),
                   _per_axis(name, "ss_cutoff", raw.get("ss_cutoff")),
                   _per_axis(name, "noise_floor", raw.get("noise_floor")))


def _per_axis(name: str, key: str, raw: Any) -> dict[str, float] | None:
    if raw is None or raw == {}:
        return None
    ok = isinstance(raw, dict) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
        for v in raw.values())
    if not ok:
        raise ValueError(f"profile {name!r}: {key} must map axes to positive numbers, got "
                         f"{raw!r}")
    return {str(ax): float(v) for ax, v in raw.items()}


@lru_cache(maxsize=32)
def _constants(path: str) -> dict[str, Any]:
    return yaml.safe_load(Path(path).read_text())


def load_config(profile: str | None = None, task: str | Path | Task | None = None
                ) -> TaxonomyConfig:
    """The taxonomy constants with one of the task's threshold profiles.

    Args:
        profile: the profile's name (None: the task's ``default_profile``).
        task: a task file or :class:`~.task.Task` (None: the default task).

    Raises:
        TaskError: the task has no such profile, or a profile lacks an axis.
    """
    t = load_task(task)
    return _config(profile or t.default_profile, t)


@lru_cache(maxsize=32)
def _config(name: str, t: Task) -> TaxonomyConfig:
    raw = _constants(str(_default_yaml()))
    if name not in t.profiles:
        raise TaskError(f"unknown taxonomy profile {name!r}; task {t.name!r} defines "
                        f"{sorted(t.profiles)} ({t.path})")
    axes = tuple(raw.get("axes", AXES))
    prof = _profile(name, t.profiles[name])
    missing = [ax for ax in axes if ax not in prof.thresholds]
    if missing:
        raise TaskError(f"{t.path}: profile {name!r} has no thresholds for axes {missing}")
    for key in ("ss_cutoff", "noise_floor"):
        stray = sorted(set(getattr(prof, key) or {}) - set(axes))
        if stray:
            raise TaskError(f"{t.path}: profile {name!r}: {key} for unknown axes {stray}")
    return TaxonomyConfig(prof, axes, raw["primitives"], raw["composites"], raw["behaviors"], t)


def default_profile(task: str | Path | Task | None = None) -> str:
    """The profile :func:`load_config` uses when none is named (the task's
    ``default_profile``)."""
    return load_task(task).default_profile
