<!-- evslip-ros2 next to an event camera driver (ROS 2 launch, XML front end):
       ros2 launch evslip.launch.xml                       (this file, from its folder)
       ros2 launch evslip.launch.xml params:=/path/to/my.params.yaml task:=/path/task.toml
     The driver is one of (each in its own package; see docs/ros2.md):
       ros2 launch metavision_driver driver_node.launch.py       (Prophesee, EventPacket evt3)
       ros2 launch libcaer_driver driver_node.launch.py          (iniVation, libcaer_cmp)
     Both publish event_camera_msgs/EventPacket on /event_camera/events with sensor-data QoS. -->
<launch>
  <arg name="params" default="$(dirname)/evslip.params.yaml"/>
  <arg name="task" default="paper"/>
  <arg name="events_topic" default="/event_camera/events"/>
  <arg name="gripper" default="none"/>
  <node pkg="evslip" exec="evslip-ros2" name="evslip" output="screen">
    <param from="$(var params)"/>
    <param name="task" value="$(var task)"/>
    <param name="events_topic" value="$(var events_topic)"/>
    <param name="gripper" value="$(var gripper)"/>
  </node>
</launch>
