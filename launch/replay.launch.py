"""Replay a recorded trial through the whole graph (player + the four processing nodes).

    ros2 launch rcbht_monitor replay.launch.py trial:=/path/to/trial [rate:=5.0]
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

NODES = ("primitive_segmenter", "behavior_composer", "anytime_composer", "failure_monitor")


def generate_launch_description():
    default = os.path.join(get_package_share_directory("rcbht_monitor"), "config",
                           "monitor.yaml")
    params = LaunchConfiguration("params_file")
    player = Node(package="rcbht_monitor", executable="wrench_player", name="wrench_player",
                  parameters=[params, {"trial": LaunchConfiguration("trial"),
                                       "rate": LaunchConfiguration("rate")}], output="screen")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default),
        DeclareLaunchArgument("trial"),
        DeclareLaunchArgument("rate", default_value="1.0"),
        player,
        *[Node(package="rcbht_monitor", executable=name, name=name, parameters=[params],
               output="screen") for name in NODES],
    ])
