"""Several nodes in one process, on one executor.

    rcbht_all_in_one --ros-args --params-file config/monitor.yaml -p trial:=DIR
    rcbht_container behavior_composer failure_monitor --ros-args --params-file config/monitor.yaml

``rcbht_all_in_one``: all nodes (the player only when a ``trial`` is given, ``-p trial:=...`` or
in the params file), for users without `ros2 launch`. ``rcbht_container``: the nodes named on
the command line (as a ROS 2 component container would host them): messages between nodes of
one process skip the wake-up of another process (Fast DDS delivers them in-process), and a
failure monitor takes the state summaries of a composer beside it directly (see
:func:`connect_in_process`). Parameters
are per node (a params file keyed by node name). The process takes the lowest ``nice`` and the
highest ``realtime_priority`` of its nodes.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from rcbht_monitor.nodes.behavior_composer import ANYTIME_PARAMS, BehaviorComposer
from rcbht_monitor.nodes.contract import PackageNode, Receiver
from rcbht_monitor.nodes.failure_monitor import FailureMonitor
from rcbht_monitor.nodes.lifecycle import MANAGED_FLAG
from rcbht_monitor.nodes.primitive_segmenter import PrimitiveSegmenter
from rcbht_monitor.nodes.spinning import run
from rcbht_monitor.nodes.wrench_player import WrenchPlayer

FACTORIES: dict[str, Callable[..., PackageNode]] = {
    "primitive_segmenter": PrimitiveSegmenter,
    "behavior_composer": BehaviorComposer,
    "anytime_composer": lambda **kw: BehaviorComposer("anytime_composer", ANYTIME_PARAMS, **kw),
    "failure_monitor": FailureMonitor,
    "wrench_player": WrenchPlayer,
}


def build(context: Context | None = None, overrides: dict[str, dict[str, Any]] | None = None,
          with_player: bool = True, names: list[str] | None = None) -> list[PackageNode]:
    """The node graph, its nodes connected in process (:func:`connect_in_process`).

    Args:
        context: the rclpy context of the nodes (None: the default one).
        overrides: parameter values by node name (``{node: {param: value}}``).
        with_player: with the wrench_player (only when ``names`` is None).
        names: the nodes to build, by their :data:`FACTORIES` name (None: all).

    Returns:
        The nodes, in the order of ``names`` (or of :data:`FACTORIES`).
    """
    overrides = overrides or {}
    if names is None:
        names = [n for n in FACTORIES if with_player or n != "wrench_player"]

    def kw(name: str) -> dict[str, Any]:
        out = {"parameter_overrides": [Parameter(k, value=v) for k, v in
                                       overrides.get(name, {}).items()]}
        if context is not None:
            out["context"] = context
        return out

    nodes = [FACTORIES[n](**kw(n)) for n in names]
    connect_in_process(nodes)
    return nodes


def connect_in_process(nodes: Sequence[PackageNode]) -> None:
    """Hand each message of a segmenter in this process straight to the composers in it, and
    each state summary of a composer straight to the failure monitor in it: no
    serialisation, no executor round, no primitives queued in between. The topics still
    carry them, for everyone else; a composer fed directly takes no copy from the topic
    (it drops its subscription), a monitor skips the copies it judged."""
    monitors: list[Receiver] = [n for n in nodes if isinstance(n, FailureMonitor)]
    composers: list[BehaviorComposer] = [n for n in nodes if isinstance(n, BehaviorComposer)]
    for n in nodes:
        if isinstance(n, BehaviorComposer) and n.summaries:
            n.local_monitors += [m.handed_over for m in monitors]
        if isinstance(n, PrimitiveSegmenter) and composers:
            n.local_composers += [c.take_local for c in composers]
            for c in composers:
                c.feed_directly()


def _host(names: list[str] | None, argv: list[str]) -> int:
    holder: list[PackageNode] = []

    def make() -> list[PackageNode]:
        holder.extend(build(with_player=_player_requested(argv), names=names))
        return holder

    def finished() -> bool:
        players = [n for n in holder if isinstance(n, WrenchPlayer)]
        return bool(players) and players[0].p["exit_when_done"] and players[0].done.is_set()

    return run(make, argv, until=finished)


def main(args: list[str] | None = None) -> int:
    return _host(None, args if args is not None else sys.argv)


def container_main(args: list[str] | None = None) -> int:
    """``rcbht_container NODE... [--ros-args ...]``: the named nodes in this process."""
    argv = args if args is not None else sys.argv
    names = remove_ros_args(argv)[1:]
    if MANAGED_FLAG in names:
        print("rcbht_container hosts unmanaged nodes only: start managed nodes one per process "
              f"(<node> {MANAGED_FLAG}; monitor.launch.py managed:=true)", file=sys.stderr)
        return 2
    bad = [n for n in names if n not in FACTORIES]
    if not names or bad or len(set(names)) != len(names):
        print(f"usage: rcbht_container NODE... [--ros-args ...]; NODE one of {list(FACTORIES)}, "
              f"each at most once (got {names})", file=sys.stderr)
        return 2
    return _host(names, argv)


def _player_requested(argv: list[str]) -> bool:
    return any("trial:=" in a for a in argv) or any(a.endswith((".yaml", ".yml")) and
                                                  _yaml_has_trial(a) for a in argv)


def _yaml_has_trial(path: str) -> bool:
    import yaml

    try:
        with open(path) as fh:
            data = yaml.safe_load(fh) or {}
    except OSError:
        return False
    return any(key.split("/")[-1] == "wrench_player" and (val or {}).get("ros__parameters", {})
               .get("trial") for key, val in data.items())


if __name__ == "__main__":
    sys.exit(main())
