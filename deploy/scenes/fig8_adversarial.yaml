# Paper Fig. 8 (Section V-C): an adversarial person. The Stretch 3 starts on the left of the 8 m x
# 6 m room and must reach the right side (x = +3); a person starting right there walks straight at
# the robot (RVO2 "adversarial" walker: heads for the robot's base, avoids only at the last moment),
# forcing it to back away. They stop just outside the plan's 0.1 m margin (crowd.adversary_standoff:
# 0.2 m between their body and the robot's footprint, arm included), hold their ground there (no
# sidestep) and follow when the robot backs off. (At 0.45 m, the robot never had to back away: with
# no monitor both methods retreated 5-18 mm and drove round them in 32 s.) They stay as long as the robot keeps
# yielding and move on once it has not backed away for leave_when_unyielding_s = 2 s (or, at the latest,
# block_s = 30 s after first reaching it: the cap), walking off towards the far wall (waypoint). So a
# robot that keeps retreating keeps the person on it, one that holds its ground sends them on their way:
# Study C reports whether and when each method resumes towards its target.
# (adversary_standoff 0, block_s unset: a person who pushes on until they touch the robot, forever.)
robot:
  name: stretch3
  start: [-3.0, 0.0, 0.0]
world:
  room: {center: [0.0, 0.0], size: [8.0, 6.0]}
  physics_hz: 100
  control_period_s: 0.1
  mocap: {rate_hz: 50, noise_std: 0.01, dropout: 0.0}
  crowd: {adversary_standoff: 0.2}
  walkers:
    adversary: {kind: adversarial, start: [3.0, 0.2], speed: 0.6, start_delay_s: 2.0, block_s: 30.0,
                leave_when_unyielding_s: 2.0,
                waypoints: [[1.5, 2.6]], route: once}
  obstacles: {}
  objects: {}
mission: {file: reach_goal_stretch3}   # deploy/missions/reach_goal_stretch3.yaml (sequencer)
