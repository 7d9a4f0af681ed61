<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ctamd_testing</name>
  <version>0.1.0</version>
  <description>What the CTAMD tests, benchmarks and the bringup supervisor share: node processes (start, SIGINT → SIGTERM → SIGKILL by PID, logs), the ROS environment of a child process, one free-domain picker, one rclpy harness and one on-disk cache of solved plans.</description>
  <maintainer email="dev@ctamd.example">CTAMD developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ctamd_testing.ros only; the rest imports without ROS -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- ctamd_testing.plans imports ctamd_model and ctamd_planner when called; they are not
       declared here, as ctamd_runtime (which the planner needs) test-depends on this package -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
