"""Replay a recorded trial through the whole graph: the player plus monitor.launch.py.

    ros2 launch rcbht_monitor replay.launch.py trial:=/path/to/trial_or_bag [rate:=5.0]
        [params_file:=...] [container:=false]
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    share = get_package_share_directory("rcbht_monitor")
    params = LaunchConfiguration("params_file")
    player = Node(package="rcbht_monitor", executable="wrench_player", name="wrench_player",
                  parameters=[params, {"trial": LaunchConfiguration("trial"),
                                       "rate": LaunchConfiguration("rate")}], output="screen")
    monitor = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(os.path.join(share, "launch", "monitor.launch.py")),
        launch_arguments={"params_file": params,
                          "container": LaunchConfiguration("container")}.items())
    return LaunchDescription([
        DeclareLaunchArgument("params_file",
                              default_value=os.path.join(share, "config", "monitor.yaml")),
        DeclareLaunchArgument("trial"),
        DeclareLaunchArgument("rate", default_value="1.0"),
        DeclareLaunchArgument("container", default_value="true",
                              description="segmenter, composer and monitor in one process"),
        monitor,
        player,
    ])
