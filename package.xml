<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hdb_collab</name>
  <version>0.1.0</version>
  <description>
    Human-robot cooperative movements through a dual hierarchical database search
    (Denisa, Nemec and Ude, ICAR 2017), with an Interaction Primitives baseline.
  </description>
  <maintainer email="maintainers@users.noreply.hdbcollab.example">hdb_collab maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-sklearn</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- hdb_evaluate's progress and figures, the demos' figures -->
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- the process helper of the demos (hdb_collab.live.processes) -->
  <exec_depend>domain_coordinator</exec_depend>
  <!-- rosbags and mcap (bags: hdb_builder, hdb_replay, hdb_record) have no rosdep key: pip, requirements.txt -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
