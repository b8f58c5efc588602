"""Taxonomy constants and threshold profiles, loaded from ``config/taxonomy.yaml``."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

AXES: tuple[str, ...] = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
PROFILES = ("reference", "online")
DEFAULT_PROFILE = "online"  # when config/taxonomy.yaml names no default_profile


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
    """Gradient thresholds ``(pimp, bpos, mpos, spos)`` per axis, optionally data-scaled."""

    name: str
    thresholds: dict[str, tuple[float, float, float, float]]
    domain_switch: DomainSwitch | None = None
    description: str = ""

    @property
    def causal(self) -> bool:
        """True when labels never depend on samples after the labelled one."""
        return self.domain_switch is None


@dataclass(frozen=True)
class TaxonomyConfig:
    """Every constant of the primitive, MC and LLB layers, plus the active profile."""

    profile: Profile
    axes: tuple[str, ...] = AXES
    prim: dict[str, Any] = field(default_factory=dict)
    mc: dict[str, Any] = field(default_factory=dict)
    llb: dict[str, Any] = field(default_factory=dict)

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
    return Profile(name, thresholds, ds, str(raw.get("description", "")).strip())


@lru_cache(maxsize=16)
def load_config(profile: str | None = None, path: str | None = None) -> TaxonomyConfig:
    """Load the taxonomy constants with the named threshold profile (default from the file)."""
    yaml_path = Path(path) if path else _default_yaml()
    raw = yaml.safe_load(yaml_path.read_text())
    name = profile or raw.get("default_profile", DEFAULT_PROFILE)
    if name not in raw["profiles"]:
        raise ValueError(f"unknown taxonomy profile {name!r}; choose one of "
                         f"{sorted(raw['profiles'])} (defined in {yaml_path})")
    axes = tuple(raw.get("axes", AXES))
    prof = _profile(name, raw["profiles"][name])
    missing = [ax for ax in axes if ax not in prof.thresholds]
    if missing:
        raise ValueError(f"profile {name!r} has no thresholds for axes {missing}")
    return TaxonomyConfig(prof, axes, raw["primitives"], raw["composites"], raw["behaviors"])


def default_profile(path: str | None = None) -> str:
    """The profile :func:`load_config` uses when none is named (the file's
    ``default_profile``, else ``online``)."""
    return load_config(None, path).profile.name
