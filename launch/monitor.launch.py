"""The four processing nodes beside a robot controller (real ROS 2 installs).

    ros2 launch rcbht_monitor monitor.launch.py [params_file:=...] [namespace:=...]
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
    ns = LaunchConfiguration("namespace")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default),
        DeclareLaunchArgument("namespace", default_value=""),
        *[Node(package="rcbht_monitor", executable=name, name=name, namespace=ns,
               parameters=[params], output="screen") for name in NODES],
    ])
