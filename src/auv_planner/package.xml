<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>auv_planner</name>
  <version>0.1.0</version>
  <description>Energy-optimal SE(3) planner: Pontryagin extremals, Lie group integrator, shooting and time law.</description>
  <maintainer email="maintainers@auv-se3.org">auv-se3 maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>auv_msgs_py</exec_depend>
  <exec_depend>auv_sim</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba-pip</exec_depend>
  <exec_depend>python3-casadi-pip</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
