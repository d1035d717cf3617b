# Paper Fig. 8 (Section V-C): an adversarial person. The Stretch 3 starts on the left of the 8 m x
# 6 m room and must reach the right side (x = +3); a person starting right there walks straight at
# the robot (RVO2 "adversarial" walker: heads for the robot's base, avoids only at the last moment),
# forcing it to back away. As a person who does this would, they stop at a short personal distance
# (crowd.adversary_standoff: 0.45 m between their body and the robot's footprint, arm included; they
# follow when the robot backs off), block the robot for block_s = 6 s from when they first got there,
# then give up and walk off towards the far wall (waypoint), out of the robot's way. The robot must
# retreat without contact and then resume towards its target: Study C reports whether and when.
# (adversary_standoff 0, block_s unset: a person who pushes on until they touch the robot, forever.)
robot:
  name: stretch3
  start: [-3.0, 0.0, 0.0]
world:
  room: {center: [0.0, 0.0], size: [8.0, 6.0]}
  physics_hz: 100
  control_period_s: 0.1
  mocap: {rate_hz: 50, noise_std: 0.01, dropout: 0.0}
  crowd: {adversary_standoff: 0.45}
  walkers:
    adversary: {kind: adversarial, start: [3.0, 0.2], speed: 0.6, start_delay_s: 2.0, block_s: 6.0,
                waypoints: [[1.5, 2.6]], route: once}
  obstacles: {}
  objects: {}
mission: {file: reach_goal_stretch3}   # deploy/missions/reach_goal_stretch3.yaml (sequencer)
