"""config/monitor.yaml from the nodes' parameter tables (:mod:`.parameters`): ``make params``
writes it, ``test/nodes/test_parameters.py`` fails when it drifts."""

from __future__ import annotations

import json
import sys
import textwrap
from collections.abc import Mapping, Sequence
from typing import Any

from rcbht_monitor.nodes import (
    behavior_composer,
    failure_monitor,
    primitive_segmenter,
    trial_recorder,
    wrench_player,
)
from rcbht_monitor.nodes.parameters import Param

HEADER = """\
# Parameters of the rcbht_monitor nodes (ros2 run ... --ros-args --params-file config/monitor.yaml).
# Generated from the nodes' declarations (rcbht_monitor/nodes/*.py PARAMS) by `make params`
# (python -m rcbht_monitor.nodes.params_file config/monitor.yaml): edit those, not this file.
# Every parameter has its default here; topic names are relative, so namespaces and remapping work;
# the keys match the node name in any namespace (/**/<node>). [run time: ...] says how a change on a
# running node (ros2 param set) is applied; [read-only] ones are refused (restart the node).
"""
COLUMN = 32  # where the comments start
WIDTH = 100


def node_params() -> dict[str, tuple[Param, ...]]:
    """Every node's table, by node name, in the order of config/monitor.yaml."""
    return {"wrench_player": wrench_player.PARAMS, "trial_recorder": trial_recorder.PARAMS,
            "primitive_segmenter": primitive_segmenter.PARAMS,
            "behavior_composer": behavior_composer.PARAMS,
            "anytime_composer": behavior_composer.ANYTIME_PARAMS,
            "failure_monitor": failure_monitor.PARAMS}


def yaml_value(x: Any) -> str:
    """A default as YAML (strings quoted, booleans lower case)."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, str):
        return json.dumps(x)
    return repr(x)


def yaml_text(nodes: Mapping[str, Sequence[Param]] | None = None) -> str:
    """config/monitor.yaml: every node's parameters with their defaults and descriptions."""
    lines = [HEADER.rstrip("\n")]
    for name, params in (nodes or node_params()).items():
        lines += ["", f"/**/{name}:", "  ros__parameters:"]
        for p in params:
            head = f"    {p.name}: {yaml_value(p.default)}"
            text = p.full_description() + (f" (one of: {', '.join(p.choices)})"
                                           if p.choices else "")
            wrapped = textwrap.wrap(text, WIDTH - COLUMN - 2, break_on_hyphens=False) or [""]
            lines.append(f"{head.ljust(COLUMN - 1)} # {wrapped[0]}")
            lines += [" " * COLUMN + f"# {w}" for w in wrapped[1:]]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write config/monitor.yaml (the path given) from the declarations."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m rcbht_monitor.nodes.params_file config/monitor.yaml",
              file=sys.stderr)
        return 2
    with open(argv[0], "w") as fh:
        fh.write(yaml_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
