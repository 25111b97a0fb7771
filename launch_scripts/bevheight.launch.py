"""ROS 2 launch file for sites with ROS installed:

    ros2 launch launch_scripts/bevheight.launch.py params_file:=config/bevheight.param.yaml \
        use_sim_time:=true image_topic:=/cam0/image_raw

The node is the `bevheight` binary (built by cargo, or by colcon through package.xml), started
as an ExecuteProcess with the same `--params-file` / `--ros-args` it takes from the shell, so the
bash launchers and this file start the same node. `respawn` restarts it when it exits with an
error (a panicked inference thread exits 1 after a last ERROR status).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.substitutions import LaunchConfiguration

ARGUMENTS = [
    ("params_file", "config/bevheight.param.yaml", "the node's parameter file"),
    ("namespace", "/", "the node's namespace (its topics are relative)"),
    ("node_name", "bevheight", "the node's name"),
    ("bevheight", "bevheight", "the binary (a path, or a name on PATH)"),
    ("use_sim_time", "false", "run on /clock (a replayed bag's time line)"),
    ("log_level", "info", "debug, info, warn, error or fatal"),
    ("image_topic", "image", "remap of the raw image input"),
    ("compressed_topic", "image/compressed", "remap of the compressed image input"),
    ("camera_info_topic", "camera_info", "remap of the CameraInfo input"),
    ("detections_topic", "detections", "remap of the Detection3DArray output"),
    ("respawn", "true", "restart the node when it exits with an error"),
]


def generate_launch_description():
    arg = LaunchConfiguration
    cmd = [
        arg("bevheight"), "node", "--params-file", arg("params_file"),
        "--ros-args",
        "-r", ["__ns:=", arg("namespace")],
        "-r", ["__node:=", arg("node_name")],
        "-p", ["use_sim_time:=", arg("use_sim_time")],
        "--log-level", arg("log_level"),
        "-r", ["image:=", arg("image_topic")],
        "-r", ["image/compressed:=", arg("compressed_topic")],
        "-r", ["camera_info:=", arg("camera_info_topic")],
        "-r", ["detections:=", arg("detections_topic")],
    ]
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, default, text in ARGUMENTS]
        + [ExecuteProcess(cmd=cmd, output="screen", sigterm_timeout="10", respawn=arg("respawn"))]
    )
