"""pairgs_node with its params file, optionally in a namespace and with RViz.

    ros2 launch pairgs_ros pairgs.launch.py scene_dir:=/data/scene
    ros2 launch pairgs_ros pairgs.launch.py scene_dir:=/data/scene namespace:=robot rviz:=true
    ros2 launch pairgs_ros pairgs.launch.py scene_dir:=/data/scene autostart:=false  # a lifecycle manager drives it

The params file's ``/**/pairgs`` applies in any namespace; ``scene_dir``, ``autostart`` and
``use_sim_time`` given here override it. The RViz config shows ``/pairgs/...``: in a namespace,
change its topics (or remap them) to follow.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description():
    share = get_package_share_directory("pairgs_ros")
    arguments = [
        DeclareLaunchArgument("scene_dir", description="scene folder: point_cloud/, cameras, language_features/"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of the pairgs node"),
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "params", "pairgs.yaml"),
                              description="the node's parameters (applied under /**/pairgs)"),
        DeclareLaunchArgument("autostart", default_value="true",
                              description="configure and activate at start; false: a lifecycle manager drives it"),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="stamp answers with /clock"),
        DeclareLaunchArgument("rviz", default_value="false", description="start RViz with rviz/pairgs.rviz"),
    ]
    pairgs = LifecycleNode(
        package="pairgs_ros", executable="pairgs_node", name="pairgs", namespace=LaunchConfiguration("namespace"),
        output="screen", emulate_tty=True,
        parameters=[LaunchConfiguration("params_file"), {
            "scene_dir": LaunchConfiguration("scene_dir"),
            "autostart": ParameterValue(LaunchConfiguration("autostart"), value_type=bool),
            "use_sim_time": ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool),
        }])
    rviz = Node(package="rviz2", executable="rviz2", name="rviz2", output="screen",
                arguments=["-d", os.path.join(share, "rviz", "pairgs.rviz")],
                parameters=[{"use_sim_time": ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)}],
                condition=IfCondition(LaunchConfiguration("rviz")))
    return LaunchDescription([*arguments, pairgs, rviz])
