# A batch of DVS events (rpg_dvs_ros dvs_msgs, ROS 2 port).
std_msgs/Header header
uint32 height
uint32 width
Event[] events
