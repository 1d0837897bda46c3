# One DVS event (rpg_dvs_ros dvs_msgs, ROS 2 port): polarity true = ON (brighter).
uint16 x
uint16 y
builtin_interfaces/Time ts
bool polarity
