# Parameters of evslip-ros2 (node name "evslip"):
#   evslip-ros2 --ros-args --params-file evslip.params.yaml
# Every parameter is listed by `evslip-ros2 --help`; durations in us (-1: wait for a service).
evslip:
  ros__parameters:
    task: paper                     # or external, or a task TOML file
    events_topic: /event_camera/events
    events_type: packet             # packet: event_camera_msgs/EventPacket; dvs: dvs_msgs/EventArray
    qos_reliability: best_effort    # the drivers publish with sensor-data QoS (best effort)
    qos_depth: 1000
    wrench_topic: ""                # e.g. /ft_sensor/wrench (geometry_msgs/WrenchStamped)
    log: ""                         # run log (HDF5), e.g. /tmp/evslip_run.h5
    feature_threads: 1              # 2: e-Harris on a second core (above ~200k ev/s)
    # ros2_control's forward_command_controller: /gripper_controller/commands, one value per
    # joint = force_pct * gripper_scale + gripper_offset
    gripper: none                   # none, topic, forward_command, action
    gripper_controller: gripper_controller
    gripper_joints: 1
    gripper_scale: 1.0
    gripper_offset: 0.0
    gripper_action: /gripper_controller/gripper_cmd
