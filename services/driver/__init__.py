"""Driver: owns the robot. Executes the controller's ``RobotCommand`` (per-step pseudo-velocity and
acceleration rows) on a backend at 100 Hz and publishes ``RobotState`` and ``SafetyStatus``.

Backends: ``sim`` integrates the robot model, driven by the world's ``WorldClock`` (lockstep: one
0.1 s control period per tick, in 10 ms substeps); ``stretch`` (hello-robot-stretch-body) and
``ridgeback_ur10`` (ur-rtde + the base's ROS 2 ``cmd_vel`` over Zenoh) drive real hardware on wall
time and fail at start with a clear message where the package or the hardware is missing.
A ``sim`` driver (re)started while the world is past t = 0 resumes the simulated robot, at rest, at
the configuration of the world's ``world/ground_truth`` (the plant is the simulated robot itself;
the scene's start pose would teleport it), publishing nothing until then.

Commands are validated at the boundary (robot name, row widths, finite values, stale or future
stamps, order): a rejected command is counted, logged and never applied. The watchdog brings the
robot to a controlled stop within its deceleration limits when no fresh command arrived for
``--watchdog-s`` (on the node's clock), reported on ``safety/status`` (ok -> stopping -> stopped).
Speed-and-separation monitoring (:mod:`services.driver.safety_monitor`, ISO/TS 15066; on unless
``--no-safety-monitor``) checks each executed velocity against the protective separation distance to
the humans of the latest ``humans/tracks`` and ``humans/detections`` and slows (``slowing``) or stops
(``stopping`` -> ``stopped``) a command's approach to a human that is too close; motion away from the
humans always passes. The human's speed in it is the tracked speed toward each robot part (plus a
covariance bound) for a confirmed, fresh track, else ISO 13855's 1.6 m/s. Its interventions are
reported on ``safety/status`` too, with the substeps in which it changed the command
(``intervened_substeps`` of ``substeps``: the share of time it intervened).
The last word on safety sits here, not in the solver.
"""
