# Vicon Tracker / Nexus / Shogun -> HumanDetections (+ MocapBasePose).
# Needs the optional dependency: pip install .[mocap]   (pyvicon-datastream; compiles the DataStream SDK)
# python -m services.mocap --config deploy/mocap/vicon.yaml
source: vicon
vicon:
  server: 192.168.1.20:801    # the Vicon PC's DataStream (--server overrides)
  retry_s: 1.0
world:
  up_axis: z                  # the client asks for z-up axes (Forward, Left, Up)
  yaw_deg: 0.0
  translation: [0.0, 0.0, 0.0]
people:
  subjects: ["person*", "human*"]   # subject names; the root segment's position is used
robot:
  body: stretch               # the robot's subject (null: none)
  forward_yaw_deg: 0.0
max_rate_hz: 50
stale_after_s: 0.5
