<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>comm_planner</name>
  <version>0.1.0</version>
  <description>
    Mutually communicative lane-change planning (level-2 persuasion game with pride, prejudice
    and inquiry, calibrated by C-MIRL on NGSIM) as a ROS 2 node suite and offline toolkit.
  </description>
  <maintainer email="maintainers@comm-planner.invalid">comm_planner maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Messages of the suite (msg_defs/ in this repository). -->
  <depend>comm_planner_msgs</depend>

  <!-- ROS 2 client library and the common interfaces the nodes publish and subscribe. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>

  <!-- Python libraries (rosdep keys). rosbags, mcap and torch have no Debian package: on a real
       ROS install, pip-install them (requirements.txt lists them), and foxglove-sdk for the
       foxglove_bridge node (no rosdep key is declared for it here). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-torch-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
