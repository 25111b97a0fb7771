"""ROS 2 launch file for sites with ROS installed:

    ros2 launch launch_scripts/bevheight.launch.py params_file:=config/bevheight.param.yaml

The node is the `bevheight` binary (not a ROS package), started as an ExecuteProcess with the
same `--params-file` / `--ros-args` it understands from the shell.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.substitutions import LaunchConfiguration


def generate_launch_description():
    params = LaunchConfiguration("params_file")
    namespace = LaunchConfiguration("namespace")
    binary = LaunchConfiguration("bevheight")
    image = LaunchConfiguration("image_topic")
    return LaunchDescription(
        [
            DeclareLaunchArgument("params_file", default_value="config/bevheight.param.yaml"),
            DeclareLaunchArgument("namespace", default_value="/"),
            DeclareLaunchArgument("bevheight", default_value="bevheight"),
            DeclareLaunchArgument("image_topic", default_value="image"),
            ExecuteProcess(
                cmd=[
                    binary, "node", "--params-file", params,
                    "--ros-args", "-r", ["__ns:=", namespace], "-r", ["image:=", image],
                ],
                output="screen",
                sigterm_timeout="10",
            ),
        ]
    )
