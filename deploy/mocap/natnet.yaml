# OptiTrack Motive -> HumanDetections (+ MocapBasePose). python -m services.mocap --config deploy/mocap/natnet.yaml
# In Motive: Streaming > NatNet on, "Transmission Type" multicast (or unicast: multicast: null),
# "Up Axis" Y (the default; set world.up_axis: z if you stream Z-up), rigid bodies named as below.
source: natnet
natnet:
  server: 192.168.1.10        # the Motive PC (--server overrides)
  local: 0.0.0.0              # local interface to receive on (the NIC on Motive's network)
  multicast: 239.255.42.99    # Motive's multicast group; null for unicast
  command_port: 1510
  data_port: 1511
  version: null               # bitstream version ("4.1"); null: what Motive reports (3.0-4.1 read)
world:
  up_axis: y                  # Motive streams y-up by default
  yaw_deg: 0.0                # the mocap x axis in the world frame
  translation: [0.0, 0.0, 0.0]  # the mocap origin in the world frame, m
people:
  rigid_bodies: ["person*", "human*"]   # a hat / helmet rigid body per person
  skeletons: ["*"]                      # every skeleton is a person (root bone = hips)
  markersets: []
robot:
  body: stretch               # the robot's rigid body (null: none); its x axis is the robot's front
  forward_yaw_deg: 0.0
max_rate_hz: 50               # Motive streams 120-360 Hz; the tracker needs far less
stale_after_s: 0.5
