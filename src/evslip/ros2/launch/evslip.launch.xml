<!-- evslip-ros2 next to an event camera driver (ROS 2 launch, XML front end):
       ros2 launch evslip.launch.xml                       (this file, from its folder)
       ros2 launch evslip.launch.xml evslip:=/path/to/evslip/.venv/bin/evslip-ros2 task:=external
     evslip is a pip package, not an ament package: the node is started by its console script
     (an <executable>, not a <node pkg=... exec=...>), which sets up its own ROS 2 environment.
     The driver is one of (each in its own package; see docs/ros2.md):
       ros2 launch metavision_driver driver_node.launch.py       (Prophesee, EventPacket evt3)
       ros2 launch libcaer_driver driver_node.launch.py          (iniVation, libcaer_cmp)
     Both publish event_camera_msgs/EventPacket on /event_camera/events with sensor-data QoS. -->
<launch>
  <arg name="evslip" default="evslip-ros2" description="the evslip-ros2 console script"/>
  <arg name="params" default="$(dirname)/evslip.params.yaml"/>
  <arg name="task" default="paper"/>
  <arg name="events_topic" default="/event_camera/events"/>
  <arg name="gripper" default="none"/>
  <executable name="evslip" output="screen"
              cmd="$(var evslip) --ros-args -r __node:=evslip --params-file $(var params) -p task:=$(var task) -p events_topic:=$(var events_topic) -p gripper:=$(var gripper)"/>
</launch>
