# Cup (paper Fig. 3/5, B >= E): the same two tasks as banner_stretch3, reversed: the base line to
# the goal first, the cup held away from the base (EE in the base frame) second.
robot: stretch3
kind: cup
goal: [3.0, 0.0]
cruise_speed: 0.2
time_indexed: true   # the base line as a path: held back, the base falls behind its reference
ee_target: [-0.02, -0.81, 0.91]
goal_tolerance: 0.1
hold_s: 0.5
timeout_s: 120
