<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- The ROS 2 package manifest, for sites with ROS: `colcon build` (with colcon-cargo and
     colcon-ros-cargo) builds the `bevheight` binary from Cargo.toml; rosdep installs the
     message packages the node's topics use. Without ROS, `cargo build` and the bash launchers in
     launch_scripts/ need none of this. -->
<package format="3">
  <name>bevheight</name>
  <version>0.1.0</version>
  <description>BEVHeight / BEVHeight++ monocular 3D detection for roadside cameras, in-process in Rust (burn): subscribes to images, CameraInfo and TF, publishes vision_msgs/Detection3DArray or autoware_perception_msgs/DetectedObjects.</description>
  <maintainer email="bevheight@example.org">bevheight maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>vision_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>autoware_perception_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <export>
    <build_type>ament_cargo</build_type>
  </export>
</package>
