"""Sequencer: runs a mission as a sequence of task hierarchies with references.

Missions (``deploy/missions/``, or a scene's ``mission`` section): banner (E >= B: the EE held in the
base frame, arm extended, over a base line to the goal at a cruise speed), cup (B >= E: the same two
tasks, reversed priority), pick-and-place (the paper's Fig. 6: pick an object with the EE -> "picked",
place it -> "placed", return the base to the start -> "done") and randomized pick/place targets
(seeded, within regions), for the Stretch 3 and the Ridgeback-UR10. A phase completes when its chosen
levels stay within tolerance for its hold time, and fails the mission after its timeout, with a reason.

Publishes ``TaskHierarchy`` on every change and every ``--republish-s`` (so a late joiner gets it) and
``MissionEvent`` (started, task_switched, picked, placed, done, failed; reliably, and every one kept
for late joiners: a query on ``mission/events/history`` returns them all, :mod:`~services.sequencer.history`);
a base line stuck at its end beside the goal re-anchors at the base (:mod:`~services.sequencer.runner`);
exits 0 after "done", 1 after
"failed", 2 if the mission cannot be loaded (e.g. a target beyond the robot's reach).
"""
