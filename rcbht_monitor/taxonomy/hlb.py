"""High-level behaviour (HLB) layer: the HIRO side-approach rules per state (spec §5)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from .behaviors import Behavior


def _state_of(t: float, sd: Sequence[float], stale: int | None) -> int:
    """Last interval [sd[k], sd[k+1]] containing ``t`` (later state wins a tie).

    A time in no interval reuses the previous LLB's state (the original's stale index); with
    nothing to reuse (the original stops there) it takes the first or the last interval.
    """
    found = None
    for k in range(len(sd) - 1):
        if sd[k] <= t <= sd[k + 1]:
            found = k
    if found is not None:
        return found
    if stale is not None:
        return stale
    return 0 if t < sd[0] else max(len(sd) - 2, 0)


def _scan(llbs: Mapping[str, list[Behavior]], sd: Sequence[float], lower: int | None,
          upper: int | None) -> tuple[dict[str, list[tuple[str, int, int]]], int | None,
                                      int | None]:
    """One round of the original's scan over every LLB of every axis: ``(label, first
    state, last state)`` of each, and the stale indices the round ends with."""
    rows_out: dict[str, list[tuple[str, int, int]]] = {}
    for axis, rows in llbs.items():
        clip = rows[-1].t2_end if rows else 0.0
        out = []
        for b in rows:
            t0, t1 = b.span
            lower = _state_of(t0, sd, lower)
            upper = _state_of(min(t1, clip), sd, upper)
            out.append((b.label, lower, upper))
        rows_out[axis] = out
    return rows_out, lower, upper


def labels_per_state(llbs: Mapping[str, list[Behavior]], sd: Sequence[float]) -> list[dict]:
    """For every state interval, the set of LLB labels of each axis that overlap it.

    The original rescans every LLB for each state, carrying its stale indices from one
    state's scan into the next. Every scan after the first starts from the indices the
    first ended with, and ends with them again, so two scans give every state's answer."""
    n_states = len(sd) - 1
    first, lower, upper = _scan(llbs, sd, None, None)
    later = _scan(llbs, sd, lower, upper)[0] if n_states > 1 else first
    return [{axis: {lab for lab, lo, up in rows if lo <= k <= up}
             for axis, rows in (first if k == 0 else later).items()}
            for k in range(n_states)]


def high_level(llbs: Mapping[str, list[Behavior]], sd: Sequence[float]) -> list[int]:
    """The HLB vector: one 0/1 per state interval of ``sd`` (Approach, Rotation, ...)."""
    states = labels_per_state(llbs, sd)
    out = []
    for k, per_axis in enumerate(states):
        if k == 0:
            ok = True
        elif k == 1:
            ok = "FX" in per_axis.get("Fx", ()) and "FX" in per_axis.get("My", ())
        elif k == 2:
            ok = "CT" in per_axis.get("Fx", ()) and "CT" in per_axis.get("My", ())
        elif k == 3:
            ok = all(bool({"FX", "AL"} & labs) for labs in per_axis.values())
        else:
            ok = False
        out.append(int(ok))
    return out
