"""The simulated world: people walking (RVO2 via :mod:`~services.world.crowd`), a motion-capture
system that sees them (noisy, unlabelled positions), static obstacles, pick-and-place objects, and
the simulated time every other service follows (``WorldClock``).

Modules: :mod:`~services.world.config` (the scene's ``world`` section), :mod:`~services.world.sim`
(the simulation, no I/O), :mod:`~services.world.robot_base` (the robot base as a disc, its arm as floor
circles the people walk round),
:mod:`~services.world.service` (Zenoh, real-time and lockstep loops), :mod:`~services.world.standin`
(a minimal lockstep partner that answers every tick, for tests and perception-only runs).
"""
