"""Node processes seen from outside: wait until a graph's nodes subscribe to their inputs,
and stop processes cleanly (the demo, the tests and the benchmarks start nodes as
processes)."""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Sequence

# the fewest subscribers each topic has once every node is up: the primitives' are both
# composers and this benchmark; the states' the segmenter (once, or twice where a state
# wakes its poll) and both composers
READY = {"wrench": 1, "state": 3, "primitives": 3, "summary": 1, "prefix": 1}


def ready_counts(together: Sequence[str], ready: dict[str, int] | None = None
                 ) -> dict[str, int]:
    """The fewest subscribers per topic of a layout hosting the ``together`` nodes in one
    process: composers beside the segmenter take its messages directly, not from the
    primitives topic.

    Args:
        together: the names of the nodes that share a process.
        ready: the counts of separate processes (None: :data:`READY`).
    """
    ready = READY if ready is None else ready
    if "primitive_segmenter" not in together:
        return dict(ready)
    direct = sum(n in together for n in ("behavior_composer", "anytime_composer"))
    return {**ready, "primitives": ready["primitives"] - direct}


def wait_for_graph(node, timeout: float = 30.0, ready: dict[str, int] | None = None
                   ) -> float | None:
    """Wait until every node of the graph subscribes to its inputs: a node still joining
    when the player starts misses the start of the first trial, and its verdicts or alarm
    would be a fragment's.

    Args:
        node: the node that looks.
        timeout: s to wait at the most.
        ready: the fewest subscribers per topic key of ``TOPICS`` (None: :data:`READY`).

    Returns:
        The seconds waited, or None after ``timeout``.
    """
    from rcbht_monitor.nodes.topics import TOPICS

    ready = READY if ready is None else ready
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if all(node.count_subscribers(TOPICS[k]) >= n for k, n in ready.items()):
            return round(time.monotonic() - t0, 2)
        time.sleep(0.05)
    return None


def stop_processes(procs: Sequence[subprocess.Popen], drain: bool = False) -> None:
    """SIGINT every process still running, wait up to 5 s each, kill the stragglers
    (``drain``: reading their piped output meanwhile, so a full pipe cannot block them)."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.communicate(timeout=5) if drain else p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate() if drain else p.wait()
