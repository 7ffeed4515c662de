<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gyro_uq</name>
  <version>0.1.0</version>
  <description>
    Monte Carlo uncertainty quantification for gyro_sim: online mergeable statistics across instances,
    rosbag2-compatible MCAP recording and playback, analysis plots (Allan deviation, convergence), and the
    thesis' UQ study (Monte Carlo, quasi-Monte Carlo, Sobol indices).
  </description>
  <maintainer email="dev@gyro-emu.invalid">gyro-emu developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>gyro_sim</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
