<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>drillarm_description</name>
  <version>0.1.0</version>
  <description>Nominal drill-arm machine data (typed plant parameters, SPEC 1) shared by the plant simulator and the controller model, and the named slot layouts of their numba kernels' parameter vectors.</description>
  <maintainer email="maintainers@drillarm.org">drillarm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
