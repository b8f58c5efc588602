"""All nodes in one process (player optional), for users without `ros2 launch`.

    rcbht_all_in_one --ros-args --params-file config/monitor.yaml -p trial:=DIR

Parameters are per node (``<node>.<param>``, or a params file keyed by node name); the player
runs only when a ``trial`` is given (``-p trial:=...`` or in the params file).
"""

from __future__ import annotations

import sys

from rclpy.parameter import Parameter

from .behavior_composer import ANYTIME, BehaviorComposer
from .common import run
from .failure_monitor import FailureMonitor
from .primitive_segmenter import PrimitiveSegmenter
from .wrench_player import WrenchPlayer


def build(context=None, overrides: dict[str, dict] | None = None, with_player: bool = True):
    """The node graph; ``overrides`` maps node name -> {param: value}."""
    overrides = overrides or {}

    def kw(name: str) -> dict:
        out = {"parameter_overrides": [Parameter(k, value=v) for k, v in
                                       overrides.get(name, {}).items()]}
        if context is not None:
            out["context"] = context
        return out

    nodes = [PrimitiveSegmenter(**kw("primitive_segmenter")),
             BehaviorComposer(**kw("behavior_composer")),
             BehaviorComposer("anytime_composer", ANYTIME, **kw("anytime_composer")),
             FailureMonitor(**kw("failure_monitor"))]
    if with_player:
        nodes.append(WrenchPlayer(**kw("wrench_player")))
    return nodes


def main(args: list[str] | None = None) -> int:
    holder: list = []

    def make():
        holder.extend(build(with_player=_player_requested(args or sys.argv)))
        return holder

    def finished() -> bool:
        players = [n for n in holder if isinstance(n, WrenchPlayer)]
        return bool(players) and players[0].p["exit_when_done"] and players[0].done.is_set()

    return run(make, args if args is not None else sys.argv, until=finished, own_process=False)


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
