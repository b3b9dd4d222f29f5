<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pam_rigs</name>
  <version>0.1.0</version>
  <description>ROS 2 node graph for pneumatic-artificial-muscle rigs: simulated and NI-DAQ plants, a pressure-regulator driver, swappable controllers and an MCAP recorder.</description>
  <maintainer email="pam-rigs@example.invalid">pam-rigs developers</maintainer>
  <license>Apache-2.0</license>

  <!-- what the code imports (test/pam_tools/test_package_xml.py compares the two) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rmw_implementation</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-casadi-pip</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-optuna</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
