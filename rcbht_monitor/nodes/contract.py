"""The contract the package's nodes keep, as the code that treats them generically relies on
it: the process loop (:mod:`.spinning`), the lifecycle wrapper (:mod:`.lifecycle`) and the
containers (:mod:`.all_in_one`)."""

from __future__ import annotations

from typing import Any, Protocol

from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.parameter import Parameter


class HostedNode(Protocol):
    """What the process loop needs of a node it spins (:func:`.spinning.run`,
    :func:`.spinning.teardown`; any rclpy ``Node`` has it): its parameters (``executor``,
    ``nice``, ``realtime_priority``), its logger and its end."""

    def has_parameter(self, name: str) -> bool: ...

    def get_parameter(self, name: str) -> Parameter: ...

    def get_logger(self) -> RcutilsLogger: ...

    def destroy_node(self) -> None: ...


class PackageNode(HostedNode, Protocol):
    """A node of this package.

    Besides :meth:`close`, its module declares every parameter it has once, in a ``PARAMS``
    table of :class:`~.parameters.Param` (``declare`` at construction, ``watch`` for
    run-time changes; config/monitor.yaml is generated from the tables), and a ``main``
    console script that hosts it with :func:`.spinning.run`. The processing nodes keep the
    contract through :class:`~.lifecycle.Steps` (whose ``destroy_node`` first destroys the
    input node it polls, if any), the player by its own ``close``.
    """

    def close(self) -> None:
        """(process exit, before the executor stops) End what runs: a running trial's last
        verdicts say ``shutdown``, the player's thread stops."""


class Receiver(PackageNode, Protocol):
    """A node that the node upstream of it in the same process feeds directly (the composer
    a segmenter's messages, the monitor a composer's state summaries:
    :func:`.all_in_one.connect_in_process`); the topic still carries them for everyone else."""

    active: bool

    def handed_over(self, data: dict[str, Any]) -> None:
        """Take one message as its sender publishes it; nothing while inactive (a managed
        node). The topic's copy of it is not taken again.

        Args:
            data: the message as the sender built it (not checked again).
        """
