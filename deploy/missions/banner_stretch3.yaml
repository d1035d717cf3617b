# Banner (paper Fig. 3/5, E >= B): the Stretch 3 keeps its arm extended away from the base (the EE
# held in the base frame: lift ~0.8 m, arm ~0.4 m out, i.e. 0.81 m beside the base, 0.91 m up) as
# its first priority, and drives along the straight line to the far side of the room at 0.2 m/s as
# its second. Done when the base is within 0.1 m of the goal for 0.5 s.
robot: stretch3
kind: banner
goal: [3.0, 0.0]
cruise_speed: 0.2
time_indexed: true   # the base line as a path: held back, the base falls behind its reference
ee_target: [-0.02, -0.81, 0.91]
goal_tolerance: 0.1
hold_s: 0.5
timeout_s: 120
