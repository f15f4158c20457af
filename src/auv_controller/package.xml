<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>auv_controller</name>
  <version>0.1.0</version>
  <description>Disturbance observer, outer-loop tracking, guidance on SE(3), the controller core and controller_node.</description>
  <maintainer email="maintainers@auv-se3.org">auv-se3 maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>auv_msgs_py</exec_depend>
  <exec_depend>auv_sim</exec_depend>
  <exec_depend>auv_planner</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
