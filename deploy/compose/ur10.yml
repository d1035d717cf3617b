# Clearpath Ridgeback + UR10: the arm through ur_rtde (image extra `ur`), the base through
# zenoh-bridge-ros2dds (its keys cmd_vel and odom, see services/driver/backends/ridgeback_ur10.py).
#   docker compose --env-file deploy/compose/ur10.env -f docker-compose.yml -f deploy/compose/ur10.yml \
#     --profile robot up            (no sim profile; --profile hardware adds mocap)
# Network: ur_rtde connects *out* to the arm controller (RTDE 30004, script upload 30002/30003,
# dashboard 29999); with its default flags nothing connects back, so the driver's bridge network
# is enough as long as the host routes to the arm (default 192.168.131.40, the driver's --ur-ip).
# Only ur_rtde's ExternalControl-URCap mode (not used by the driver) needs the arm to reach the
# driver on 50002. zenoh-bridge-ros2dds on the Ridgeback connects to the router: on this machine at
# tcp/127.0.0.1:7447, from another one at ROUTER_PUBLISH (set it to this machine's address there).
# BASE_POSE_SOURCE=mocap (ur10.env) makes the driver take the base pose from mocap (--base-pose-source,
# through SM2ITH_BASE_POSE_SOURCE; needs --profile hardware, see deploy/README.md).
services:
  driver:
    image: sm2ith:ur
    build:
      args: {EXTRAS: ur}
    environment:
      SM2ITH_BASE_POSE_SOURCE: ${BASE_POSE_SOURCE:-odom}
      SM2ITH_UR_IP: ${UR_IP:-192.168.131.40}  # the arm controller (the driver's --ur-ip)
