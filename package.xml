<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uda_ros</name>
  <version>0.1.0</version>
  <description>
    Instance-guided unsupervised domain adaptation of semantic segmentation for mobile robots:
    a source-trained network labels RGB-D frames, a semantic TSDF map renders multi-view-consistent
    pseudo-labels, a promptable instance segmenter refines them, and the network is fine-tuned
    on the robot, while it maps, with no human labels.
  </description>
  <maintainer email="uda-ros@example.org">uda_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
