"""The four processing nodes beside a robot controller (real ROS 2 installs).

    ros2 launch rcbht_monitor monitor.launch.py [params_file:=...] [namespace:=...]
        [container:=false]

By default (``container:=true``) the behavior_composer and the failure_monitor share one
``rcbht_container`` process: the monitor takes each state summary straight from the composer
(the lowest state-to-verdict latency; docs/performance.md). ``container:=false`` runs every
node as a process of its own.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ALWAYS = ("primitive_segmenter", "anytime_composer")
PAIRED = ("behavior_composer", "failure_monitor")  # one process with container:=true


def generate_launch_description():
    default = os.path.join(get_package_share_directory("rcbht_monitor"), "config",
                           "monitor.yaml")
    params = LaunchConfiguration("params_file")
    ns = LaunchConfiguration("namespace")
    together = LaunchConfiguration("container")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default),
        DeclareLaunchArgument("namespace", default_value=""),
        DeclareLaunchArgument("container", default_value="true",
                              description="composer and monitor in one process"),
        *[Node(package="rcbht_monitor", executable=name, name=name, namespace=ns,
               parameters=[params], output="screen") for name in ALWAYS],
        *[Node(package="rcbht_monitor", executable=name, name=name, namespace=ns,
               parameters=[params], output="screen", condition=UnlessCondition(together))
          for name in PAIRED],
        # no name: it would rename both nodes of the process
        Node(package="rcbht_monitor", executable="rcbht_container", arguments=list(PAIRED),
             namespace=ns, parameters=[params], output="screen",
             condition=IfCondition(together)),
    ])
