<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>drillarm_plant</name>
  <version>0.1.0</version>
  <description>Electro-hydraulic drill-arm plant simulator (slew motor + worm gear, pitch cylinder + linkage), the scenarios and the plant node.</description>
  <maintainer email="maintainers@drillarm.org">drillarm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>drillarm_msgs_py</exec_depend>
  <exec_depend>drillarm_description</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
