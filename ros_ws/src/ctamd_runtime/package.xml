<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ctamd_runtime</name>
  <version>0.1.0</version>
  <description>The one main loop of every CTAMD node: spin until Ctrl-C or SIGTERM, then clean up and exit 0; a configuration error exits with a message and a code, never a traceback from a shutdown race.</description>
  <maintainer email="dev@ctamd.example">CTAMD developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>ctamd_testing</test_depend>
  <test_depend>std_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
