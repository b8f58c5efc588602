"""JSON form of an encoding (schema ``rcbht.encoding/1``): per axis the thresholds and every
layer with every field."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from rcbht_monitor.taxonomy.behaviors import Behavior, mc_code_name
from rcbht_monitor.taxonomy.encoder import Encoding

SCHEMA = "rcbht.encoding/1"


def behavior_dict(b: Behavior) -> dict[str, Any]:
    d = asdict(b)
    d["mc1"], d["mc2"] = mc_code_name(b.mc1), mc_code_name(b.mc2)
    return d


def encoding_dict(enc: Encoding, trial: str | None = None) -> dict[str, Any]:
    """Every layer of every axis as plain JSON types."""
    axes = {}
    for ax, lay in enc.axes.items():
        axes[ax] = {
            "thresholds": dict(zip(("pimp", "bpos", "mpos", "spos"), lay.thresholds)),
            "segments": [asdict(p) for p in lay.segments],
            "primitives": [asdict(p) for p in lay.primitives],
            "composites": [asdict(m) for m in lay.composites],
            "behaviors": [behavior_dict(b) for b in lay.behaviors],
        }
    return {
        "schema": SCHEMA,
        "trial": trial,
        "profile": enc.profile,
        "n_samples": enc.n_samples,
        "t_start": enc.t_start,
        "t_end": enc.t_end,
        "states": [{"name": n, "start": t} for n, t in enc.states],
        "state_vector": enc.state_vector,
        "hlb": enc.hlb,
        "axes": axes,
    }
