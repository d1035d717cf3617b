"""The in-process crossing probe runs both prediction models against the world's own people and says
whether their runs were the same."""

from __future__ import annotations

from experiments.interaction_probe import ProbeRun, main, same


def test_probe_prints_each_models_run_and_the_pairing(capsys):
    assert main(["--horizons", "1", "--duration", "0.3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[3] for line in lines[:2]] == ["sm2ith", "cvmm"]
    assert "min clearance" in lines[0] and lines[2].strip() in ("-> the same run", "-> different runs")


def test_same_uses_study_bs_pairing_test():
    a = ProbeRun("sm2ith", 1.0, 20.0, 0.1, 0.150, 1.0)
    assert same(a, ProbeRun("cvmm", 1.0, 20.05, 0.3, 0.152, 1.0))
    assert not same(a, ProbeRun("cvmm", 1.0, 20.2, 0.1, 0.150, 1.0))
    assert not same(a, ProbeRun("cvmm", 1.0, 20.0, 0.1, 0.140, 1.0))
