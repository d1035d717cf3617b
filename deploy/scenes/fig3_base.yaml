# Paper Fig. 3 (Section V-A): the banner and cup tasks. A room of 8 m x 6 m centred on the origin;
# the Stretch 3 starts on the left (x = -3) and must cross to the right (x = +3) along a time-indexed
# base line at 0.2 m/s (its reference is at x = -3 + 0.2 t: held back, the base falls behind it), its
# arm held out 0.81 m to its right (-y). Up to three people, always starting from the same places,
# are timed to meet the robot, so that keeping one task costs the other (the paper's Fig. 5):
# - h1 walks slowly head-on at the arm (along y = -0.8, against the robot, 0.3 m/s), meeting it ~10 s
#   in near x = -1, and, instructed to, keeps to that line (a "scripted" walker: the paper's Fig. 5,
#   "the human slowly approaches the robot arm"): the arm must retract (cup, B >= E) or the base give
#   way (banner, E >= B);
# - h2 crosses the base's path from the far wall (+y), reaching it ~15 s in near x = 0;
# - h3 crosses from the near wall (-y), through the arm first, ~17 s in near x = 0.4.
# h2 and h3 walk their routes once but, as people do, avoid each other and the robot, arm included,
# with their personal space (RVO2 "reactive" walkers; people who avoid the robot fully on their own
# leave it no conflict to resolve: with all three reactive, both methods drove the 3-person cup run
# 0.3 mm off the line in 30 s, the people keeping their personal space to 0.149 m).
# Variants: fig3_{banner,cup}_{1,2,3}h.yaml (the mission and how many people are enabled).
robot:
  name: stretch3
  start: [-3.0, 0.0, 0.0]
world:
  room: {center: [0.0, 0.0], size: [8.0, 6.0]}
  physics_hz: 100
  control_period_s: 0.1
  mocap: {rate_hz: 50, noise_std: 0.01, dropout: 0.0}
  walkers:
    h1: {kind: scripted, start: [3.0, -0.8], waypoints: [[-3.6, -0.8]], route: once, speed: 0.3}
    h2: {kind: reactive, start: [0.2, 2.6], waypoints: [[0.2, -2.6]], route: once, speed: 0.5,
         start_delay_s: 10.0, enabled: false}
    h3: {kind: reactive, start: [0.6, -2.6], waypoints: [[0.6, 2.6]], route: once, speed: 0.5,
         start_delay_s: 13.6, enabled: false}
  obstacles: {}
  objects: {}
