"""The four processing nodes beside a robot controller (real ROS 2 installs).

    ros2 launch rcbht_monitor monitor.launch.py [params_file:=...] [namespace:=...]
        [container:=false] [managed:=true] [task:=TASK.yaml] [model:=MODEL.npz] [record:=FOLDER]

``task`` (a task file: states, sample period, thresholds, topics) and ``model`` (a bundle
trained for it), when given, override the parameters file for every node; unset: the
parameters file's (by default the shipped hiro_snap task and bundle).

By default (``container:=true``) the primitive_segmenter, the behavior_composer and the
failure_monitor share one ``rcbht_container`` process: the composer takes each segmenter
message, and the monitor each state summary, straight from the node before it (the lowest
state-to-verdict latency and CPU; docs/performance.md); the anytime_composer runs in a process
of its own. ``container:=false`` runs every node as a process of its own.
``managed:=true`` starts every node as a managed (lifecycle) node (``--managed``), each in a
process of its own (``container`` is then ignored): they wait unconfigured for a lifecycle
manager or ``ros2 lifecycle set`` (docs/internals.md, "Managed (lifecycle) nodes").
``record:=FOLDER`` adds a trial_recorder writing a bag per trial and LABELS.csv into FOLDER
(docs/tasks.md, "Record your trials").
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ALWAYS = ("anytime_composer",)
# one process with container:=true: the state path
PAIRED = ("primitive_segmenter", "behavior_composer", "failure_monitor")


def _nodes(context):
    """The nodes, with ``task`` / ``model`` added to their parameters only when given."""
    params = [LaunchConfiguration("params_file").perform(context)]
    extra = {k: LaunchConfiguration(k).perform(context) for k in ("task", "model")}
    extra = {k: v for k, v in extra.items() if v}
    if extra:
        params.append(extra)
    ns = LaunchConfiguration("namespace")
    managed = LaunchConfiguration("managed").perform(context).lower() in ("true", "1")
    flag = ["--managed"] if managed else []
    together = "false" if managed else LaunchConfiguration("container")
    record = LaunchConfiguration("record").perform(context)
    recorder = [Node(package="rcbht_monitor", executable="trial_recorder", name="trial_recorder",
                     namespace=ns, parameters=[*params, {"output": record}], arguments=flag,
                     output="screen")] if record else []
    return [
        *recorder,
        *[Node(package="rcbht_monitor", executable=name, name=name, namespace=ns,
               parameters=params, arguments=flag, output="screen") for name in ALWAYS],
        *[Node(package="rcbht_monitor", executable=name, name=name, namespace=ns,
               parameters=params, arguments=flag, output="screen",
               condition=UnlessCondition(together))
          for name in PAIRED],
        # no name: it would rename every node of the process
        Node(package="rcbht_monitor", executable="rcbht_container", arguments=list(PAIRED),
             namespace=ns, parameters=params, output="screen",
             condition=IfCondition(together)),
    ]


def generate_launch_description():
    default = os.path.join(get_package_share_directory("rcbht_monitor"), "config",
                           "monitor.yaml")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default),
        DeclareLaunchArgument("namespace", default_value=""),
        DeclareLaunchArgument("container", default_value="true",
                              description="segmenter, composer and monitor in one process"),
        DeclareLaunchArgument("managed", default_value="false",
                              description="lifecycle nodes, one process each (no container)"),
        DeclareLaunchArgument("task", default_value="",
                              description="task file for every node ('': the parameters')"),
        DeclareLaunchArgument("model", default_value="",
                              description="model bundle for the monitor ('': the parameters')"),
        DeclareLaunchArgument("record", default_value="",
                              description="a folder: also record the trials there ('': no)"),
        OpaqueFunction(function=_nodes),
    ])
