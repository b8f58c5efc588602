"""The nodes' parameters, declared once: each node's :class:`Param` table gives its name,
default, description, range or choices, and whether a change at run time is applied (how) or
refused (read-only). :func:`declare` declares a table with rclpy ``ParameterDescriptor`` s;
:func:`watch` validates run-time changes in the on-set callback and applies them in the
post-set callback, so ``ros2 param set`` is either applied or refused with a reason, never
accepted and ignored. ``config/monitor.yaml`` is generated from the tables
(``python -m rcbht_monitor.nodes.parameters config/monitor.yaml``; a test checks it is up to
date)."""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.node import Node


@dataclass(frozen=True)
class Param:
    """One node parameter.

    Attributes:
        name, default, description: as declared (the default's type is the parameter's).
        runtime: how a change on a running node is applied ("" = read-only: refused).
        low, high: the inclusive range of a number (None: unbounded on that side).
        choices: the allowed values of a string (empty: any).
    """

    name: str
    default: Any
    description: str
    runtime: str = ""
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()

    def descriptor(self) -> ParameterDescriptor:
        """The rclpy descriptor: description (with the run-time behaviour), range, read-only."""
        d = ParameterDescriptor(name=self.name, description=self.full_description(),
                                read_only=not self.runtime)
        if self.choices:
            d.additional_constraints = "one of: " + ", ".join(self.choices)
        if isinstance(self.default, bool) or (self.low is None and self.high is None):
            return d
        if isinstance(self.default, int):
            d.integer_range = [IntegerRange(from_value=int(_bound(self.low, -2**63)),
                                            to_value=int(_bound(self.high, 2**63 - 1)), step=0)]
        else:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(_bound(self.low, -sys.float_info.max)),
                to_value=float(_bound(self.high, sys.float_info.max)), step=0.0)]
        return d

    def full_description(self) -> str:
        """The description and what a change at run time does."""
        how = f"run time: {self.runtime}" if self.runtime else "read-only"
        return f"{self.description} [{how}]"

    def check(self, value: Any) -> None:
        """Refuse a value not among the choices.

        Raises:
            ValueError: ``value`` is not one of them (the message names them).
        """
        if self.choices and value not in self.choices:
            raise ValueError(f"parameter {self.name!r} must be one of "
                             f"{', '.join(self.choices)}; got {value!r}")

    def with_default(self, default: Any, description: str | None = None) -> Param:
        """This parameter with another default (and description), for a variant node."""
        return dataclasses.replace(self, default=default,
                                   description=description or self.description)


def _bound(x: float | None, unbounded: float) -> float:
    return unbounded if x is None else x


def variant(params: Sequence[Param], changes: Mapping[str, tuple[Any, str | None]]
            ) -> tuple[Param, ...]:
    """A parameter table for a variant node.

    Args:
        params: the table.
        changes: ``name -> (default, description)`` of the parameters that differ.

    Returns:
        ``params`` with those defaults and descriptions.
    """
    return tuple(p.with_default(*changes[p.name]) if p.name in changes else p for p in params)


PRIORITY = (
    Param("nice", 0, "added to the niceness of the node's process (< 0 needs privileges)"),
    Param("realtime_priority", 0, "1-99: SCHED_FIFO at this priority where allowed "
          "(CAP_SYS_NICE / rtprio limit); 0: normal scheduling", low=0, high=99),
)


def executor_param(description: str = "events (rclpy's events executor: less CPU and "
                   "latency) | single (single-threaded)") -> Param:
    """The ``executor`` parameter every node has (:func:`~.spinning.make_executor` reads it)."""
    return Param("executor", "events", description, choices=("events", "single"))


def wrench_params(depth_help: str) -> tuple[Param, Param]:
    """``wrench_qos`` and ``wrench_depth``, as every node that subscribes to the wrench has
    them (:func:`~.qos.wrench_qos` reads them); ``depth_help``: when samples queue up."""
    return (Param("wrench_qos", "sensor_data", "wrench subscription: sensor_data (best effort) "
                  "| reliable", choices=("sensor_data", "reliable")),
            Param("wrench_depth", 5000, f"wrench subscription queue depth (samples buffered "
                  f"{depth_help})", low=1))


def declare(node: Node, params: Sequence[Param]) -> dict[str, Any]:
    """Declare ``params`` with their descriptors; return their values.

    Raises:
        ValueError: a value of the wrong type, out of range or not among the choices (the
            message names the node, the parameter and what it must be).
    """
    out = {}
    for p in params:
        try:
            out[p.name] = node.declare_parameter(p.name, p.default, p.descriptor()).value
        except ParameterException as exc:
            raise ValueError(f"{node.get_name()}: parameter {p.name!r}: {_range_text(p)}"
                             f"({exc})") from None
        try:
            p.check(out[p.name])
        except ValueError as exc:
            raise ValueError(f"{node.get_name()}: {exc}") from None
    return out


KINDS = {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}


def _range_text(p: Param) -> str:
    kind = KINDS.get(type(p.default), type(p.default).__name__)
    if p.low is None and p.high is None:
        return f"must be {kind} "
    return f"must be {kind} in {_fmt(p.low)}-{_fmt(p.high)} "


def _fmt(x: float | None) -> str:
    return "" if x is None else f"{x:g}"


def watch(node: Node, params: Sequence[Param], apply: Mapping[str, Callable[[Any], None]],
          check: Mapping[str, Callable[[Any], Any]] | None = None) -> None:
    """Handle run-time changes of ``params`` (read-only ones rclpy refuses itself): the
    on-set callback checks the choices, then ``check[name]``; the post-set callback calls
    ``apply[name]``. Parameters of other owners (``use_sim_time``) pass through.

    Args:
        node: the node that declared them.
        params: its table.
        apply: per run-time parameter, what applies a new value.
        check: per parameter, what checks a new value before it is accepted: it raises
            ValueError with the reason to refuse, and returns what ``apply`` gets
            (default: the value).

    Raises:
        ValueError: a parameter that is not read-only has no ``apply`` (it would be
            accepted and ignored), or ``apply`` names a read-only one.
    """
    table = {p.name: p for p in params}
    mutable = {p.name for p in params if p.runtime}
    if mutable != set(apply):
        raise ValueError(f"{node.get_name()}: run-time parameters {sorted(mutable)} and their "
                         f"handlers {sorted(apply)} differ")
    check = check or {}
    prepared: dict[str, Any] = {}

    def on_set(changes) -> SetParametersResult:
        ready = {}
        for change in changes:
            p = table.get(change.name)
            if p is None:
                continue
            try:
                p.check(change.value)
                fn = check.get(p.name)
                ready[p.name] = fn(change.value) if fn else change.value
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        prepared.clear()
        prepared.update(ready)
        return SetParametersResult(successful=True)

    def after_set(changes) -> None:
        for change in changes:
            if change.name in prepared:
                apply[change.name](prepared.pop(change.name))

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(after_set)


def values(node: Node, params: Sequence[Param]) -> dict[str, Any]:
    """The current values of the declared ``params`` (run-time changes included)."""
    return {p.name: node.get_parameter(p.name).value for p in params}
