<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lpv_ident</name>
  <version>0.1.0</version>
  <description>
    Online data-driven LPV identification of a turboshaft engine with MLOS-ELM, a T700-class
    engine simulator, and ROS 2 nodes serving the identified state-space matrices.
  </description>
  <maintainer email="lpv-ident@example.com">lpv_ident developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- pip-only keys: python3-rosbags-pip is in rosdistro's python.yaml; osqp has no key there
       (checked at ros/rosdistro 8468e88, August 2026), rosdep/lpv_ident.yaml defines one. -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-osqp-pip</exec_depend>
  <!-- launch/lpv_ident.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
