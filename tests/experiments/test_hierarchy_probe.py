"""The in-process probe of Study A's cup conflict runs each controller and says what it measured."""

from __future__ import annotations

import pytest

from experiments.hierarchy_probe import main


def test_probe_prints_the_line_distance_and_rejects_unknown_controllers(capsys):
    assert main(["base only", "--duration", "0.3"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("base only") and "line distance mean" in out and "EE error mean    (none)" in out
    with pytest.raises(SystemExit) as stop:
        main(["sm3ith"])
    assert stop.value.code == 2 and "unknown controller" in capsys.readouterr().err
