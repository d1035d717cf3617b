# Paper Fig. 6 (Section V-B): pick and place among people. A room of 8 m x 6 m centred on the
# origin; the robot starts on the left (x = -3), picks the red hat from the far-right corner, places
# it on the near-right side and drives back to its start. One or two people stand at the room's long
# walls and cross to the opposite wall each time the robot sets off on a new leg (mission events
# "started" and "task_switched"), crossing its path; they avoid each other and the robot, arm
# included (RVO2 "reactive" walkers). The release delays are timed to the Ridgeback-UR10 (0.5 m/s);
# the Stretch 3 scenes (0.2 m/s) delay them so that the people still meet it on its way.
# Variants: fig6_{stretch,ridgeback}_{1,2}h.yaml.
robot:
  name: stretch3
  start: [-3.0, 0.0, 0.0]
world:
  room: {center: [0.0, 0.0], size: [8.0, 6.0]}
  physics_hz: 100
  control_period_s: 0.1
  mocap: {rate_hz: 50, noise_std: 0.01, dropout: 0.0}
  walkers:
    # across the room along y, through the middle of the start -> pick and place -> end legs
    h1: {kind: reactive, start: [0.5, -2.5], waypoints: [[0.5, 2.5], [0.5, -2.5]], route: on_event,
         release_on: [started, task_switched], speed: 0.6, release_delay_s: 1.0}
    # the other way, from the far wall to the near one and back, across the start -> pick and place -> end
    # legs nearer the start (both cross the whole room and stop at a wall, never on the robot's way)
    h2: {kind: reactive, start: [-0.8, 2.6], waypoints: [[-0.8, -2.6], [-0.8, 2.6]], route: on_event,
         release_on: [started, task_switched], speed: 0.6, release_delay_s: 1.5, enabled: false}
  obstacles:
    pillar: {center: [-1.5, -2.2], radius: 0.25}
  objects:
    hat: {position: [2.5, 2.0, 0.7]}
