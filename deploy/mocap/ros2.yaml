# A ROS 2 people tracker's geometry_msgs/msg/PoseArray -> HumanDetections.
# Run zenoh-bridge-ros2dds on the ROS 2 machine, connected to the SM2ITH router; it publishes the
# topic /people/poses on the Zenoh key people/poses (CDR payload).
# python -m services.mocap --config deploy/mocap/ros2.yaml
source: ros2
ros2:
  topic: people/poses         # the ROS 2 topic without its leading '/' (--topic overrides)
  frame_id: null              # e.g. "map": reject arrays in another frame; null: accept any
world:
  up_axis: z                  # ROS frames are z-up
  yaw_deg: 0.0                # the array's frame in the SM2ITH world frame
  translation: [0.0, 0.0, 0.0]
people:
  poses: ["*"]                # every pose (named pose0, pose1, ...) is a person
max_rate_hz: 50
stale_after_s: 1.0
