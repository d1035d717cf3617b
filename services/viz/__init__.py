"""The viz: robot, humans, plans, predictions, tasks and solver timing, live in Rerun.

``python -m services.viz --save run.rrd`` (or ``--spawn``, ``--connect rerun+http://HOST:9876/proxy``,
``--serve-web`` for a headless robot; sinks combine) subscribes to the robot's topics and draws the
robot as its collision spheres, the base and EE plans, each human's track with its covariance
ellipse, intimate space (0.45 m) and predicted trajectory (from the predictor and from the plan),
static obstacles, task targets (the active one highlighted), and plots solver time, iterations and
status on the message stamps' timeline, in a layout sent as a blueprint. A live viz never truncates
an existing ``--save`` file (a restart after a crash): it records to ``run.1.rrd``, ``run.2.rrd``... instead.

``python -m services.viz convert FILE.mcap... --save out.rrd`` does the same offline from a recording.

Library: :mod:`~services.viz.scene` (message -> Rerun archetypes, pure), :mod:`~services.viz.blueprint`,
:mod:`~services.viz.sinks`, :mod:`~services.viz.logger`.
"""
