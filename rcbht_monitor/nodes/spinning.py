"""A node process's life: rclpy started without its signal handlers, the nodes spun on
the executor their parameters ask for until SIGINT/SIGTERM, then a clean shutdown."""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from rcbht_monitor.nodes.contract import HostedNode
from rcbht_monitor.nodes.realtime import quiet_gc, set_priority

EXECUTORS = ("events", "single")
FINAL_GRACE = 0.5  # s a process of finalized nodes still spins (the last replies go out)


def make_executor(nodes: Sequence[HostedNode], context=None):
    """The executor the nodes' ``executor`` parameters ask for: ``events`` (rclpy's C++
    events executor; docs/performance.md compares the two) only when every node asks for it,
    else ``single``; ``single`` where rclpy has no events executor (older Jazzy).

    Raises:
        ValueError: an ``executor`` parameter names neither.
    """
    kinds = {str(n.get_parameter("executor").value) for n in nodes if n.has_parameter("executor")}
    bad = kinds - set(EXECUTORS)
    if bad:
        raise ValueError(f"parameter 'executor' must be one of {EXECUTORS}, got {sorted(bad)}")
    if kinds == {"events"}:
        events = events_executor()
        if events is None:
            nodes[0].get_logger().warning("this rclpy has no events executor: single-threaded")
        else:
            return events(context=context)
    return SingleThreadedExecutor(context=context)


def events_executor():
    """rclpy's events executor class, or None where this rclpy has none."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        return None
    return EventsExecutor


def run(make_nodes: Callable[[], Sequence[HostedNode]], args: list[str] | None = None,
        until: Callable[[], bool] | None = None) -> int:
    """Host nodes in this process: init rclpy without its signal handlers, set the process
    priority the nodes ask for (:func:`set_priority`), spin them on the executor they ask
    for (:func:`make_executor`) until SIGINT/SIGTERM (or ``until()``, or every node a
    managed one shut down: :func:`finalized`), then shut down cleanly (the loop wakes every
    0.1 s).

    Args:
        make_nodes: builds the nodes, once rclpy is up.
        args: the command line (its first item names the process in an error line).
        until: True when the process is done (e.g. the player's last trial).

    Returns:
        The exit status: 0, or 1 when a node cannot start (a missing file, a bad parameter,
        task or bundle), after one error line naming the cause, no traceback.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    try:
        nodes = list(make_nodes())
        set_priority(nodes)
    except (OSError, ValueError) as exc:  # a bad parameter, file, task or bundle: say which
        name = os.path.basename(args[0]) if args else "rcbht node"
        print(f"[ERROR] [{name}]: {exc}", file=sys.stderr, flush=True)
        rclpy.shutdown()
        return 1
    quiet_gc()
    executor = make_executor(nodes)
    for n in nodes:
        executor.add_node(n)
    try:
        while not stop and rclpy.ok() and not (until and until()) and not finalized(nodes):
            executor.spin_once(timeout_sec=0.1)
    finally:
        teardown(executor, nodes)
    return 0


def finalized(nodes: Sequence[HostedNode]) -> bool:
    """Every node is a managed one shut down (``finalized`` the monotonic time it was) for
    :data:`FINAL_GRACE` s."""
    times = [getattr(n, "finalized", None) for n in nodes]
    return all(times) and time.monotonic() - max(times) > FINAL_GRACE


def teardown(executor, nodes: Sequence[HostedNode], context=None) -> None:
    """Close the nodes (``close()`` where they have one: a
    :class:`~.contract.PackageNode`), stop the executor, shut rclpy down."""
    for n in nodes:
        close = getattr(n, "close", None)
        if close:
            close()
    executor.shutdown(timeout_sec=1.0)
    for n in nodes:
        n.destroy_node()
    if rclpy.ok(context=context):
        rclpy.shutdown(context=context)
