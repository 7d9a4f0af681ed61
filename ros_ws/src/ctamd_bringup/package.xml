<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ctamd_bringup</name>
  <version>0.1.0</version>
  <description>Bringup of the CTAMD valve suite: engine parameter YAML, launch file, process supervisor, engine-speed profile player, rosbag2 recorder and run analysis.</description>
  <maintainer email="dev@ctamd.example">CTAMD developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ctamd_runtime</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>ctamd_interfaces</exec_depend>
  <exec_depend>ctamd_model</exec_depend>
  <exec_depend>ctamd_planner</exec_depend>
  <exec_depend>ctamd_sim</exec_depend>
  <exec_depend>ctamd_driver</exec_depend>
  <exec_depend>ctamd_testing</exec_depend>   <!-- the process code of the supervisor -->
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>          <!-- the composed node serves the driver's services -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosbags is on PyPI only (pip install rosbags) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
