"""The floor of a node's CPU at a sensor's rate: an rclpy node that takes the wrench and state
messages and does nothing with them (raw wrench bytes, as the segmenter reads them; rclpy's
events executor where there is one). ``benchmarks/latency.py --floor`` runs it beside the
graph and reports its CPU with the nodes'."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    from geometry_msgs.msg import WrenchStamped
    from std_msgs.msg import String

    from rcbht_monitor.nodes.qos import latched, wrench_qos
    from rcbht_monitor.nodes.spinning import run
    from rcbht_monitor.nodes.topics import TOPICS

    def make():
        import rclpy

        node = rclpy.create_node("empty_node")
        node.declare_parameter("executor", "events")
        node.create_subscription(WrenchStamped, TOPICS["wrench"], lambda _: None,
                                 wrench_qos("sensor_data", 5000), raw=True)
        node.create_subscription(String, TOPICS["state"], lambda _: None, latched(10))
        return [node]

    return run(make, sys.argv)  # on the executor the node's `executor` parameter names


if __name__ == "__main__":
    sys.exit(main())
