"""The process settings that keep the message path prompt: the nodes' ``nice`` and
``realtime_priority`` on every thread, and the cyclic garbage collector out of the way."""

from __future__ import annotations

import gc
import os
from collections.abc import Sequence

from rcbht_monitor.nodes.contract import HostedNode
from rcbht_monitor.nodes.parameters import PRIORITY

GC_THRESHOLD = (50_000, 20, 100)  # a layer rebuild allocates tens of thousands of objects



def quiet_gc() -> None:
    """Keep the cyclic garbage collector out of the message path: what exists after start-up
    (the model, rclpy) is frozen out of every collection, and young collections come less
    often (the layers allocate many short-lived objects and free them by reference count)."""
    gc.collect()
    gc.freeze()
    gc.set_threshold(*GC_THRESHOLD)


def set_priority(nodes: Sequence[HostedNode]) -> None:
    """Apply the nodes' ``nice`` and ``realtime_priority`` to every thread of their process
    (DDS's included; threads started later inherit them); nodes sharing a process give it
    the lowest nice and the highest realtime priority among them. A priority the process
    may not take (no CAP_SYS_NICE, no rtprio limit) is a warning; scheduling stays normal.

    Raises:
        ValueError: a ``realtime_priority`` outside 0-99.
    """
    asked = [{k.name: int(n.get_parameter(k.name).value) for k in PRIORITY
              if n.has_parameter(k.name)}
             for n in nodes]
    bad = [a["realtime_priority"] for a in asked if not 0 <= a.get("realtime_priority", 0) <= 99]
    if bad:
        raise ValueError(f"parameter 'realtime_priority' must be 0-99, got {bad[0]}")
    nice = min((a["nice"] for a in asked if "nice" in a), default=0)
    rt = max((a.get("realtime_priority", 0) for a in asked), default=0)
    if not (nice or rt):
        return
    tasks = "/proc/self/task"
    tids = [int(t) for t in os.listdir(tasks)] if os.path.isdir(tasks) else [0]
    try:
        for tid in tids:
            try:
                if nice:
                    os.setpriority(os.PRIO_PROCESS, tid,
                                   os.getpriority(os.PRIO_PROCESS, tid) + nice)
                if rt:
                    os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(rt))
            except ProcessLookupError:
                continue  # the thread ended meanwhile
    except (OSError, AttributeError) as e:  # PermissionError; no such call on this system
        nodes[0].get_logger().warning(
            f"nice {nice} / realtime_priority {rt} not applied ({e}): a negative nice or "
            "SCHED_FIFO needs CAP_SYS_NICE or limits (limits.conf: '@realtime - rtprio 99', "
            "'@realtime - nice -10')")
