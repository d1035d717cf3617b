"""The viewer layout: the 3D scene on the left, solver timing, iterations, status and events on the right."""

from __future__ import annotations

import rerun.blueprint as rrb


def default_blueprint() -> rrb.Blueprint:
    """The layout the viz sends with every recording (see :mod:`services.viz.scene` for the entities)."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="scene", origin="/world"),
            rrb.Vertical(
                rrb.TimeSeriesView(name="solver time (ms)", origin="/plots/solver_ms"),
                rrb.TimeSeriesView(name="solver iterations", origin="/plots/iterations"),
                rrb.TimeSeriesView(name="solve status (0 ok, 1 shifted, 2 brake, 3 failed)", origin="/plots/status"),
                rrb.TimeSeriesView(name="humans: nearest distance to the base (m)", origin="/plots/humans"),
                rrb.TextLogView(name="events", origin="/log"),
                row_shares=[2, 2, 1, 2, 2],
            ),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),  # the view gets the width; a click opens them
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"),
    )
