"""What the online cores send each other: schema names, the flags that make a verdict
incomplete, primitives as dicts, and the wall stamps a verdict's latency is computed from."""

from __future__ import annotations

import time
from typing import Any

from rcbht_monitor.taxonomy.primitives import Primitive

PRIMITIVE_SCHEMA = "rcbht.primitive/3"  # /3: prefix field 'contact'
SUMMARY_SCHEMA = "rcbht.state_summary/2"
PREFIX_SCHEMA = "rcbht.prefix/2"  # /2: field 'contact'
P_FAILURE_SCHEMA = "rcbht.p_failure/1"
STAGES = ("to_segmenter", "segmenter", "to_composer", "composer", "to_monitor", "monitor")
SENT_PLAUSIBLE = 5.0  # s: a source timestamp older than this (or in the future) is a skewed clock
INCOMPLETE = ("state-late", "samples-lost", "sample-rejected", "joined-mid-trial",
              "primitives-missing", "profile-mismatch", "too-few-samples", "interrupted",
              "unknown-state", "task-mismatch", "too-short", "second-writer")


def stage_walls(sent: float | None, start: float | None, emitted: float | None, received: float
           ) -> list[float] | None:
    """The wall stamps of a summary's or prefix-features' way so far: the state message's
    publication (its DDS source timestamp; its arrival when unknown) and arrival at the
    segmenter (for a prefix: both its emission), the checkpoint's emission, its arrival at
    the composer, and now (the composer's answer is built)."""
    if not (start and emitted):
        return None  # a segmenter that does not stamp its messages
    return [sent or start, start, emitted, received, time.time()]


def sent_wall(source_ns: int, arrived: float) -> float | None:
    """The wall time a message was published, from its DDS source timestamp (None when
    unknown or implausible: the publisher's clock is not this machine's)."""
    sent = source_ns / 1e9
    return sent if source_ns and 0.0 <= arrived - sent < SENT_PLAUSIBLE else None


def latency_stages(walls: list[float] | None, received: float, now: float
                   ) -> dict[str, float] | None:
    """Milliseconds per stage (:data:`STAGES`) from a message's ``walls`` plus its arrival at
    the monitor and the verdict time; they add up to ``latency_ms``."""
    if not walls or len(walls) != len(STAGES) - 1:
        return None
    marks = [*walls, received, now]
    return {name: round(1000 * (b - a), 3) for name, a, b in zip(STAGES, marks, marks[1:])}


def add_latency(out: dict[str, Any], start: float | None, walls: list[float] | None,
           received: float) -> None:
    """Add ``latency_ms`` (wall time since the first of the ``walls``, else since ``start``)
    and ``stages_ms`` to a verdict, now."""
    now = time.time()
    start = walls[0] if walls else start
    if start:
        out["latency_ms"] = round(1000 * (now - start), 3)
    stages = latency_stages(walls, received, now)
    if stages:
        out["stages_ms"] = stages


def primitive_dict(p: Primitive) -> dict[str, float]:
    """A segment's line as the fields of a ``primitive`` message."""
    return {"t_start": p.t_start, "t_end": p.t_end, "gradient": p.gradient, "avg": p.avg,
            "max": p.max, "min": p.min}


def primitive_of(d: dict[str, Any]) -> Primitive:
    """The (unlabelled) segment a ``primitive`` message or an open segment describes."""
    return Primitive(d["avg"], d["max"], d["min"], d["t_start"], d["t_end"], d["gradient"])
