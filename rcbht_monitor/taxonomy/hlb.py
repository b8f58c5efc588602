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


def labels_per_state(llbs: Mapping[str, list[Behavior]], sd: Sequence[float]) -> list[dict]:
    """For every state interval, the set of LLB labels of each axis that overlap it."""
    n_states = len(sd) - 1
    states: list[dict[str, set[str]]] = []
    lower = upper = None
    for k in range(n_states):
        per_axis: dict[str, set[str]] = {}
        for axis, rows in llbs.items():
            labels: set[str] = set()
            clip = rows[-1].t2_end if rows else 0.0
            for b in rows:
                t0, t1 = b.span
                t1 = min(t1, clip)
                lower = _state_of(t0, sd, lower)
                upper = _state_of(t1, sd, upper)
                if lower <= k <= upper:
                    labels.add(b.label)
            per_axis[axis] = labels
        states.append(per_axis)
    return states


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
