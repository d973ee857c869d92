<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>quad_smc</name>
  <version>0.1.0</version>
  <description>Quadrotor flight stack with sliding-mode control and offset cancellation for nonidentical rotors: plant simulator, attitude/altitude controllers, position tracker and rotor identification.</description>
  <maintainer email="quad-smc@example.com">quad_smc developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every module imported under quad_smc/, quad_sim/ and launch/ has its rosdep key here
       (test/test_package.py checks it). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <!-- the actions, in this repository's interfaces/quad_smc_interfaces (docs/interfaces.md, "Actions") -->
  <exec_depend>quad_smc_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- no system package: pip key; it brings lz4 and zstandard (compressed MCAP chunks) -->
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- a second MCAP reader for recovered bags (the mcap module) -->
  <test_depend>mcap-ros2-support</test_depend>
  <test_depend>python3-ruff-pip</test_depend>
  <!-- the flight report rendered headless (test_bags_driver.py) -->
  <test_depend>chromium-browser</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
