"""What the online cores send each other: schema names, the flags that make a verdict
incomplete (and a trial's flags, one per kind), primitives as dicts, and the wall stamps a
verdict's latency is computed from."""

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
              "unknown-state", "task-mismatch", "too-short", "second-writer", "no-states",
              "sparse-samples")
MAX_VALUES = 8  # values one flag kind lists (the first ones); more are counted
MAX_VALUE_CHARS = 200  # characters of one flag's value
MAX_SENT = 40  # flags one message of the segmenter carries; the next nodes add a few


class Flags:
    """A trial's flags, aggregated: one flag per kind and value (``kind:value``, `` (xN)``
    when it happened N > 1 times), at most :data:`MAX_VALUES` values per kind (then
    ``kind:+N more``), counted kinds summed (``samples-lost:<total>``). So a trial with
    thousands of repeated states or loss events still sends a few short flags."""

    def __init__(self) -> None:
        self._values: dict[str, dict[str, int]] = {}  # kind -> value -> times (in order)
        self._more: dict[str, int] = {}  # kind -> values beyond MAX_VALUES
        self._sums: dict[str, int] = {}  # counted kinds -> total

    def add(self, kind: str, value: str = "") -> None:
        """One occurrence of ``kind`` (with ``value``, e.g. the state's name)."""
        value = value[:MAX_VALUE_CHARS]
        values = self._values.setdefault(kind, {})
        if value in values:
            values[value] += 1
        elif len(values) < MAX_VALUES:
            values[value] = 1
        else:
            self._more[kind] = self._more.get(kind, 0) + 1

    def count(self, kind: str, n: int) -> None:
        """``n`` more of a counted kind (``kind:<total>``)."""
        self._values.setdefault(kind, {})
        self._sums[kind] = self._sums.get(kind, 0) + int(n)

    def has(self, kind: str) -> bool:
        return kind in self._values

    def keep_only(self, *kinds: str) -> None:
        """Forget every kind but ``kinds``."""
        for kind in [k for k in self._values if k not in kinds]:
            del self._values[kind]
            self._more.pop(kind, None)
            self._sums.pop(kind, None)

    def render(self) -> list[str]:
        """The flags as message strings, at most :data:`MAX_SENT`."""
        out: list[str] = []
        for kind, values in self._values.items():
            if kind in self._sums:
                out.append(f"{kind}:{self._sums[kind]}")
                continue
            for value, times in values.items():
                out.append((f"{kind}:{value}" if value else kind) +
                           (f" (x{times})" if times > 1 else ""))
            if kind in self._more:
                out.append(f"{kind}:+{self._more[kind]} more")
        if len(out) > MAX_SENT:
            out = [*out[:MAX_SENT - 1], f"flags-cut:{len(out) - MAX_SENT + 1}"]
        return out


def stage_walls(sent: float | None, start: float | None, emitted: float | None, received: float
           ) -> list[float] | None:
    """The wall stamps of a summary's or prefix-features' way so far.

    Args:
        sent: the state message's publication (its DDS source timestamp), if known.
        start: its arrival at the segmenter (for a prefix: the prefix's emission).
        emitted: the checkpoint's (or prefix's) emission by the segmenter.
        received: its arrival at the composer.

    Returns:
        ``[sent or start, start, emitted, received, now]`` (now: the composer's answer is
        built), or None when the segmenter did not stamp its message.
    """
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
    """Milliseconds per stage (:data:`STAGES`); they add up to ``latency_ms``.

    Args:
        walls: the message's wall stamps (:func:`stage_walls`).
        received: its arrival at the monitor (wall).
        now: the verdict's time (wall).

    Returns:
        Stage name -> ms, or None without (complete) ``walls``.
    """
    if not walls or len(walls) != len(STAGES) - 1:
        return None
    marks = [*walls, received, now]
    return {name: round(1000 * (b - a), 3) for name, a, b in zip(STAGES, marks, marks[1:])}


def add_latency(out: dict[str, Any], start: float | None, walls: list[float] | None,
           received: float) -> None:
    """Add ``latency_ms`` and ``stages_ms`` to a verdict, now.

    Args:
        out: the verdict (changed in place).
        start: the state message's arrival at the segmenter (wall), used without ``walls``.
        walls: the message's wall stamps (:func:`stage_walls`); latency counts from the
            first.
        received: its arrival at the monitor (wall).
    """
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
