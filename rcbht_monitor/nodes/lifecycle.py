"""The processing nodes in steps, and their managed (lifecycle) flavour.

Every processing node class builds itself in the steps of the ROS 2 node lifecycle
(:class:`Steps`): ``setup`` reads the task, the profile and the bundle (configure), ``start``
creates its publishers, subscriptions and timers (activate), ``finish(why)`` ends the running
trial (deactivate, shutdown), and what ``start`` created is destroyed again on deactivate. An
unmanaged node (the default) runs ``setup`` and ``start`` in its constructor; the same class
started with ``--managed`` (:func:`flavour`) is a ``rclpy.lifecycle`` node (:class:`Managed`)
that runs them on the lifecycle transitions, and says each transition on /diagnostics
(``rcbht: lifecycle``: OK active, STALE inactive or unconfigured with the reason, ERROR a
configure that failed, with the reason).
"""

from __future__ import annotations

import functools
import sys
import time
import traceback
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.utilities import remove_ros_args

from rcbht_monitor.nodes.spinning import run
from rcbht_monitor.nodes.topics import TOPICS

MANAGED_FLAG = "--managed"
STATUS = "rcbht: lifecycle"
DEACTIVATED = "deactivated"  # the reason a running trial ends on deactivate (its flag's value)
ENTITIES = ("publisher", "subscription", "timer")


class Steps:
    """The construction steps a processing node implements (mixed in before ``Node``).

    ``setup()`` raises OSError or ValueError naming the cause (a missing file, a bad
    parameter, task or bundle); ``start()`` creates the node's inputs and outputs;
    ``finish(why)`` ends a running trial (its last verdicts flagged ``interrupted:<why>``);
    ``close_inputs()`` releases what ``start`` created besides the node's own entities (an
    input node); ``forget()`` drops what ``setup`` built. With :meth:`close` and
    :meth:`destroy_node` a Steps node keeps :class:`~.contract.PackageNode`.
    """

    active = False
    kept: set[int] = set()

    def setup(self) -> None:
        raise NotImplementedError

    def start(self) -> None:
        raise NotImplementedError

    def finish(self, why: str) -> None:
        """End the running trial (nothing to do for a node that holds none)."""

    def close_inputs(self) -> None:
        """Release what ``start`` made beside the node's own entities."""

    def forget(self) -> None:
        """Drop what ``setup`` built."""

    def bring_up(self) -> None:
        """(constructor) Unmanaged: configure and activate at once."""
        self.setup()
        self.open()

    def open(self) -> None:
        """``start``; :meth:`shut` destroys every entity made from now on (by ``start`` or
        later, e.g. a timer a parameter change re-creates)."""
        self.kept = {id(e) for kind in ENTITIES for e in self._entities(kind)}
        self.active = True
        self.start()

    def shut(self, why: str) -> None:
        """End the running trial, then destroy what was made since :meth:`open`."""
        if not self.active:
            return
        self.finish(why)
        self.active = False
        self.close_inputs()
        for kind in reversed(ENTITIES):
            for entity in self._entities(kind):
                if id(entity) not in self.kept:
                    getattr(self, f"destroy_{kind}")(entity)

    def _entities(self, kind: str) -> list:
        return list(getattr(self, f"{kind}s"))

    def close(self) -> None:
        """(process exit) End the running trial: its last verdicts say ``shutdown``."""
        if self.active:
            self.finish("shutdown")

    def destroy_node(self) -> None:
        """Release what ``start`` made beside the node's entities (:meth:`close_inputs`),
        then destroy the node."""
        self.close_inputs()
        super().destroy_node()


def logged(transition: Callable) -> Callable:
    """A transition callback whose unexpected exception is logged with its traceback before
    rclpy turns it into ERROR (and :meth:`Managed.on_error`) without a word."""
    @functools.wraps(transition)
    def call(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            return transition(self, state)
        except Exception as exc:
            self.get_logger().error(f"{transition.__name__}: {type(exc).__name__}: {exc}\n"
                                    f"{traceback.format_exc(limit=6)[-2000:]}")
            raise
    return call


class Managed:
    """The lifecycle transitions of a :class:`Steps` node (mixed in before it, with
    ``LifecycleNode`` last: :func:`managed`)."""

    def bring_up(self) -> None:
        """(constructor) Nothing yet but the ``rcbht: lifecycle`` status publisher (not a
        lifecycle one: it says why the node is inactive)."""
        self.pub_lifecycle = self.create_publisher(DiagnosticArray, TOPICS["diagnostics"], 10)
        self.configured = False
        self.finalized: float | None = None  # shut down at (monotonic): a process of
        # managed nodes only then exits (spinning.run)
        self._refuse_unknown_transitions()

    def _refuse_unknown_transitions(self) -> None:
        """A transition the current state has not (``activate`` while unconfigured) raises
        RCLError in rclpy's change_state service callback, which ends the spin (the process);
        refuse it instead: ``success: false`` and a warning naming the state."""
        service = getattr(self, "_service_change_state", None)
        if service is None:  # (no communication interface)
            return
        inner = service.callback

        def change_state(request, response):
            try:
                return inner(request, response)
            except _rclpy.RCLError as exc:
                self.get_logger().warning(
                    f"transition {request.transition.id} {request.transition.label!r} refused "
                    f"in state {self._state_machine.current_state[1]!r}: {exc}")
                response.success = False
                return response
        service.callback = change_state

    @logged
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.setup()
        except (OSError, ValueError) as exc:  # the reason, logged and on /diagnostics
            self.forget()
            return self.failed("configure", exc, "unconfigured")
        self.configured = True
        return self.say(DiagnosticStatus.STALE, "configured, inactive: no verdicts until "
                        "activated", "inactive")

    @logged
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.open()
        except (OSError, ValueError) as exc:
            self.shut("activate failed")
            return self.failed("activate", exc, "inactive")
        return self.say(DiagnosticStatus.OK, "active", "active", super().on_activate(state))

    @logged
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.shut(DEACTIVATED)
        return self.say(DiagnosticStatus.STALE, "deactivated (lifecycle): no verdicts until "
                        "activated again; a running trial ended interrupted", "inactive",
                        super().on_deactivate(state))

    @logged
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.unconfigure()
        return self.say(DiagnosticStatus.STALE, "cleaned up (lifecycle): unconfigured, no "
                        "verdicts", "unconfigured")

    @logged
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.shut("shutdown")
        self.unconfigure()
        self.finalized = time.monotonic()
        return self.say(DiagnosticStatus.STALE, "shut down (lifecycle): finalized, no verdicts",
                        "finalized")

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """(a transition raised: logged by :func:`logged`) Release everything: unconfigured."""
        self.shut("error")
        self.unconfigure()
        return self.say(DiagnosticStatus.ERROR, "a transition raised (see the log): "
                        "unconfigured", "unconfigured")

    def unconfigure(self) -> None:
        """Drop what configure built."""
        self.forget()
        self.configured = False

    def failed(self, transition: str, exc: Exception, state: str) -> TransitionCallbackReturn:
        """A transition that could not be made: its reason on the log and on /diagnostics.

        Args:
            transition: the transition's name (``configure``, ``activate``).
            exc: what made it fail (an OSError or ValueError naming the cause).
            state: the state the node stays in.

        Returns:
            ``FAILURE``.
        """
        text = f"{transition} failed: {exc}"
        self.get_logger().error(text)
        return self.say(DiagnosticStatus.ERROR, text, state, TransitionCallbackReturn.FAILURE)

    def say(self, level: bytes, text: str, state: str,
            result: TransitionCallbackReturn = TransitionCallbackReturn.SUCCESS
            ) -> TransitionCallbackReturn:
        """Publish the ``rcbht: lifecycle`` status: the node's state and why.

        Args:
            level: the status level (``DiagnosticStatus.OK``, ``STALE`` or ``ERROR``).
            text: why the node is in ``state`` (the status's message).
            state: the lifecycle state it is in now (its ``state`` value).
            result: what the transition callback that says it returns.

        Returns:
            ``result``.
        """
        st = DiagnosticStatus(level=level, name=STATUS, message=text,
                              hardware_id=self.get_fully_qualified_name(),
                              values=[KeyValue(key="state", value=state)])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_lifecycle.publish(arr)
        return result


_FLAVOURS: dict[type[Steps], type[Steps]] = {}


def managed(cls: type[Steps]) -> type[Steps]:
    """The managed flavour of a :class:`Steps` node class (one class per node class)."""
    if cls not in _FLAVOURS:
        _FLAVOURS[cls] = type(f"Managed{cls.__name__}", (Managed, cls, LifecycleNode),
                              {"__doc__": f"{cls.__name__} as a managed (lifecycle) node."})
    return _FLAVOURS[cls]


def is_managed(argv: list[str] | None) -> bool:
    """``--managed`` among the arguments (before ``--ros-args``)."""
    return MANAGED_FLAG in remove_ros_args(list(argv or []))


def flavour(cls: type[Steps], argv: list[str] | None) -> type[Steps]:
    """The node class ``cls``, managed when the command line says ``--managed``."""
    return managed(cls) if is_managed(argv) else cls


def run_node(cls: type[Steps], args: list[str] | None = None, *init: Any) -> int:
    """``<node> [--managed] [--ros-args ...]``: a process of one node of class ``cls``, a
    lifecycle node given ``--managed``.

    Args:
        cls: the node class.
        args: the command line (None: ``sys.argv``).
        *init: the class's positional arguments (the anytime composer's name and table).

    Returns:
        The exit status (:func:`.spinning.run`).
    """
    argv = args if args is not None else sys.argv
    return run(lambda: [flavour(cls, argv)(*init)], argv)
