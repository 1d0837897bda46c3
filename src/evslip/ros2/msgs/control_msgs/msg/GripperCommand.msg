# control_msgs/GripperCommand (ros-controls/control_msgs): the goal of a gripper action.
float64 position
float64 max_effort
