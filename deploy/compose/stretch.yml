# Hello Robot Stretch 3: the driver on the robot's own computer, through stretch_body (image extra `stretch`).
#   docker compose --env-file deploy/compose/stretch.env -f docker-compose.yml -f deploy/compose/stretch.yml \
#     --profile robot up            (no sim profile: the people are real; --profile hardware adds mocap)
# Needs HELLO_FLEET_ID (the robot's id, e.g. stretch-se3-3001) and the robot's ~/stretch_user
# (HELLO_FLEET_PATH), which hold stretch_body's calibrated parameter files; mounted read-only.
# The devices are the udev names stretch_body opens (Hello Robot's udev rules make them); a device
# missing on the host stops `up` with an error naming it. A USB reset re-creates the nodes: restart
# the driver then. BASE_POSE_SOURCE=mocap (stretch.env) makes the driver take the base pose from mocap
# (--base-pose-source, through SM2ITH_BASE_POSE_SOURCE; needs --profile hardware, see deploy/README.md).
services:
  driver:
    image: sm2ith:stretch
    build:
      args: {EXTRAS: stretch}
    devices:
      - /dev/hello-motor-left-wheel:/dev/hello-motor-left-wheel
      - /dev/hello-motor-right-wheel:/dev/hello-motor-right-wheel
      - /dev/hello-motor-lift:/dev/hello-motor-lift
      - /dev/hello-motor-arm:/dev/hello-motor-arm
      - /dev/hello-pimu:/dev/hello-pimu
      - /dev/hello-wacc:/dev/hello-wacc
      - /dev/hello-dynamixel-head:/dev/hello-dynamixel-head
      - /dev/hello-dynamixel-wrist:/dev/hello-dynamixel-wrist
      - /dev/hello-lrf:/dev/hello-lrf
    environment:
      HELLO_FLEET_PATH: /stretch_user
      HELLO_FLEET_ID: ${HELLO_FLEET_ID:?set HELLO_FLEET_ID to the robot id, e.g. stretch-se3-3001}
      SM2ITH_BASE_POSE_SOURCE: ${BASE_POSE_SOURCE:-odom}
    volumes:
      - ${HELLO_FLEET_PATH:-~/stretch_user}:/stretch_user:ro
