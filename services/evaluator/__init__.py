"""The evaluator service: metrics of a run, from what the stack publishes, written to ``summary.json``.

It listens (it publishes nothing but its heartbeat, so it is never on the lockstep chain) to the
world's ground truth — collisions, the closest approach and the time in a person's intimate space
are computed from it (:mod:`services.evaluator.metrics`), never from the controller's own view —,
the controller's plans (solver step times, what each step executed: ``steps`` per kind) and
commands (holds), the driver's safety status and robot state (the steps its separation monitor held
back) and the sequencer's mission events, and writes ``<--out>/summary.json`` every ``--write-s`` and when it
stops. Events it missed (it subscribed after the sequencer sent ``started``) it asks the sequencer's
event history for (:mod:`services.sequencer.history`). Next to the summary it keeps
``evaluator_state.json``, everything accumulated so far: an evaluator restarted by the same launcher
goes on from it (``--restore auto``) instead of overwriting the summary with an empty history.
``python -m services.evaluator.session`` runs a whole scenario and prints the summary
(that is ``make run``).
"""
