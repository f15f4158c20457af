<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>auv_bringup</name>
  <version>0.1.0</version>
  <description>The auv-se3 application: scenarios, mission runners (batch, in-process ROS, OS processes), launch files, metrics, figures, auv-mission and auv-bag.</description>
  <maintainer email="maintainers@auv-se3.org">auv-se3 maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>auv_msgs_py</exec_depend>
  <exec_depend>auv_sim</exec_depend>
  <exec_depend>auv_planner</exec_depend>
  <exec_depend>auv_controller</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-distributed-pip</exec_depend>
  <exec_depend>python3-pyarrow-pip</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
