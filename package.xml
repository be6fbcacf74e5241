<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>condition_monitoring_sim</name>
  <version>0.1.0</version>
  <description>Simulated machines with known faults (planetary gearbox, vibratory soil compactor) and a diagnostics node that detects them: modal tracking, FRF estimation, rosbag2-compatible MCAP recording and replay.</description>
  <maintainer email="maintainers@users.noreply.github.com">condition_monitoring_sim maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every module the nodes, the CLI and the launch files import, by its rosdep key
       (checked against ros/rosdistro's rosdep/*.yaml and jazzy/distribution.yaml;
       test/test_package_deps.py keeps this list and the imports in step). What has no
       key (threadpoolctl, dask, distributed) is optional: setup.py's extras blas, fleet. -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- pip: mcap-ros2-support, which brings mcap and its lz4 and zstandard -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- pip: rosbags, whose type system decodes a bag's own schemas (bag export, analyze
       on types not installed); also the independent reader the recording tests use -->
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-catkin-pkg-modules</test_depend>
  <test_depend>python3-packaging</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
