"""The verdict codec: a verdict (the ``rcbht predict`` schema plus flags, completeness and
latency) as a REP 107 ``DiagnosticStatus`` on ``rcbht/verdict`` and ``/diagnostics``, and back.
Field by field in docs/messages.md."""

from __future__ import annotations

import json
import math

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue


def level_of(v: dict) -> int:
    """OK success, ERROR failure (a confident one), WARN uncertain or incomplete, STALE when
    the model cannot judge."""
    outcome = v.get("outcome", v["verdict"])
    if outcome == "unknown":
        return DiagnosticStatus.STALE
    if outcome == "uncertain" or not v["complete"]:
        return DiagnosticStatus.WARN
    return DiagnosticStatus.ERROR if outcome == "failure" else DiagnosticStatus.OK


def why(v: dict) -> str:
    """What a printed verdict line adds after its figures: the anytime alarm's time, else
    the uncertain reason (and the side it leans to) and the failure class; empty for a plain
    verdict."""
    if v["checkpoint"] == "alarm":
        return f"  anytime alarm at t={v['t']:.2f} s, inside the state"
    out = f"  why: {v['failure_class']}" if v["failure_class"] else ""
    if v.get("uncertain_reason"):
        out = f"  {v['uncertain_reason']} (leans {v['verdict']}){out}"
    return out


def _number(x: float | None) -> str:
    return "" if x is None else "nan" if math.isnan(x) else f"{x:.6f}"


def status(v: dict, model: str) -> DiagnosticStatus:
    """The REP 107 status of one verdict (name ``rcbht: <checkpoint>``; the anytime alarm's
    is ``rcbht: alarm``): its level (:func:`level_of`), the outcome as the message, the
    values of docs/messages.md.

    Args:
        v: the verdict (the ``rcbht predict`` schema).
        model: the bundle that judged it (its ``model`` value).
    """
    outcome = v.get("outcome", v["verdict"])
    values = {"outcome": outcome, "verdict": v["verdict"], "p_failure": _number(v["p_failure"]),
              "novelty": _number(v.get("novelty")),
              "uncertain_reason": v.get("uncertain_reason") or "",
              "decision": v.get("decision") or "",
              "failure_class": v["failure_class"] or "", "trial": v["trial"], "model": model,
              "decision_ms": f"{v['decision_ms']:.3f}", "complete": str(v["complete"]).lower(),
              "flags": json.dumps(list(v["flags"]))}  # a JSON array: no name forges a flag
    if "latency_ms" in v:
        values["latency_ms"] = f"{v['latency_ms']:.3f}"
    if "stages_ms" in v:  # where the latency went: name=ms, space-separated
        values["latency_stages_ms"] = " ".join(f"{k}={x:.3f}" for k, x in v["stages_ms"].items())
    if v["checkpoint"] == "alarm":  # the anytime alarm: when (message time) and in which state
        values.update(t=repr(v["t"]), state=v.get("state") or "")
    elif v.get("alarm_t") is not None:
        values["alarm_t"] = repr(v["alarm_t"])
    message = outcome + (f" ({v['uncertain_reason']})" if v.get("uncertain_reason") else "") + \
        (" (anytime alarm)" if v["checkpoint"] == "alarm" else "") + \
        ("" if v["complete"] else " (incomplete)")
    return DiagnosticStatus(level=level_of(v), name=f"rcbht: {v['checkpoint']}",
                            message=message, hardware_id=v["trial"],
                            values=[KeyValue(key=k, value=str(x)) for k, x in values.items()])


def parse_status(st) -> dict:
    """A ``rcbht/verdict`` DiagnosticStatus back to the ``rcbht predict`` schema."""
    values = {kv.key: kv.value for kv in st.values}
    p = float(values.get("p_failure", "nan"))
    word = st.message.split(" ")[0]
    novelty = values.get("novelty")
    out = {"trial": values.get("trial", st.hardware_id),
           "checkpoint": st.name.split(": ", 1)[-1],
           "verdict": values.get("verdict", word), "p_failure": p,
           "failure_class": values.get("failure_class") or None,
           "outcome": values.get("outcome", word),
           "novelty": float(novelty) if novelty else None,
           "uncertain_reason": values.get("uncertain_reason") or None,
           "decision": values.get("decision") or None}
    if "t" in values:  # the anytime alarm
        out["t"] = float(values["t"])
    if "latency_ms" in values:
        out["latency_ms"] = float(values["latency_ms"])
    if values.get("latency_stages_ms"):
        out["stages_ms"] = {k: float(x) for k, x in
                            (kv.split("=", 1) for kv in values["latency_stages_ms"].split())}
    out["complete"] = values.get("complete", "true") == "true"
    out["flags"] = _flags(values.get("flags", ""))
    return out


def _flags(text: str) -> list[str]:
    """The flags value (a JSON array) as a list; anything else as one flag."""
    try:
        flags = json.loads(text) if text else []
    except ValueError:
        return [text]
    return [str(f) for f in flags] if isinstance(flags, list) else [text]
