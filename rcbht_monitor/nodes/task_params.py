"""The ``task`` parameter of the nodes: the task file they serve and its topic names."""

from __future__ import annotations

from rclpy.node import Node

from rcbht_monitor.taxonomy.task import Task, load_task


def node_task(node: Node) -> Task:
    """The task of a node's ``task`` parameter ("" = the shipped default).

    Raises:
        FileNotFoundError, TaskError: as :func:`~rcbht_monitor.taxonomy.task.load_task`.
    """
    return load_task(str(node.get_parameter("task").value) or None)


def input_topic(task: Task, kind: str) -> str:
    """The name of an input topic (``wrench`` or ``state``): the task's (remappable)."""
    return task.topics[kind]
