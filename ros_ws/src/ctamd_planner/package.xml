<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ctamd_planner</name>
  <version>0.1.0</version>
  <description>Minimum-ohmic-loss CTAMD valve trajectories (Nelder–Mead in the phase plane), a reference optimum, the cubic baseline, a per-speed cache and a thin planner node.</description>
  <maintainer email="dev@ctamd.example">CTAMD developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ctamd_runtime</exec_depend>
  <exec_depend>ctamd_interfaces</exec_depend>
  <exec_depend>ctamd_model</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>ctamd_sim</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
