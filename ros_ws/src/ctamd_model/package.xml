<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ctamd_model</name>
  <version>0.1.0</version>
  <description>Physics of the cogging-torque-assisted motor drive (CTAMD) valve actuator: parameters, torque maps, forward/inverse dynamics, ohmic loss and lift metrics. Pure numpy/scipy, no rclpy.</description>
  <maintainer email="dev@ctamd.example">CTAMD developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
