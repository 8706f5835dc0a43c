<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bowsim_nodes</name>
  <version>0.1.0</version>
  <description>ROS 2 nodes of the bowsim bowed-string simulator: simulator, gesture, classifier, recorder, replay and Rerun bridge, with launch files and configuration. The numerics come from the ROS-free Python package bowsim_core (pip install the repository root).</description>
  <maintainer email="bowsim@example.org">bowsim developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>bowsim_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- bowsim_core, numba, mcap, mcap-ros2-support and rerun-sdk come from pip
       (pip install -e <repo root>), see the README. -->

  <!-- Test dependencies are optional: the suite runs with pytest from the repository root. -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
