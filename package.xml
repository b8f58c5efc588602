<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rcbht_monitor</name>
  <version>0.1.0</version>
  <description>
    RCBHT force/torque failure monitor for cantilever-snap assembly: a ROS-free taxonomy core
    (primitives, motion composites, low- and high-level behaviours), an SVM failure classifier
    and rclpy nodes that replay or watch a 6-axis wrench stream and publish per-state verdicts.
  </description>
  <maintainer email="dev@rcbht.invalid">rcbht_monitor developers</maintainer>
  <license>Apache-2.0</license>

  <!-- every module the package imports at run time (rosdep keys); ROS 2 first -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_lifecycle</exec_depend>      <!-- managed nodes (rclpy.lifecycle, nodes/lifecycle.py) -->
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>      <!-- parameter descriptors (nodes/parameters.py) -->
  <exec_depend>ament_index_python</exec_depend>  <!-- launch files, the installed config -->
  <exec_depend>launch</exec_depend>              <!-- launch/*.launch.py -->
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-sklearn</exec_depend>     <!-- training (rcbht train, evaluate) -->
  <exec_depend>python3-joblib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>  <!-- rcbht plot, evaluation figures -->
  <exec_depend>python3-tqdm</exec_depend>
  <!-- rosbags (rosbag2 bags: rcbht convert, replaying a bag) has no rosdep key that
       resolves to an apt package (Debian/Ubuntu do not package it): pip install rosbags.
       Trial folders, the live nodes and predict work without it. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>  <!-- pyproject.toml: timeout = 600 -->
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
