<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>drillarm_sim</name>
  <version>0.1.0</version>
  <description>drillarm offline tools: the offline closed loop (plant + controllers), the PSO tuner and its objective, and the paper reproduction.</description>
  <maintainer email="maintainers@drillarm.org">drillarm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>drillarm_msgs_py</exec_depend>
  <exec_depend>drillarm_description</exec_depend>
  <exec_depend>drillarm_plant</exec_depend>
  <exec_depend>drillarm_control</exec_depend>
  <exec_depend>drillarm_bringup</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
