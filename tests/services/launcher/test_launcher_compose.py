"""``python -m services.launcher.compose``: writes the compose files from the scenario, --check finds them stale."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from services.launcher.compose import BASE_FILE, SECURE_FILE, main

REPO = Path(__file__).resolve().parents[3]


def test_check_fails_on_a_stale_file_and_writing_makes_it_current(tmp_path, capsys):
    (tmp_path / "deploy" / "scenarios").mkdir(parents=True)
    shutil.copy(REPO / "deploy/scenarios/default.yaml", tmp_path / "deploy/scenarios/default.yaml")
    assert main(["--root", str(tmp_path), "--check"]) == 1
    assert "out of date: docker-compose.yml, deploy/compose/secure.yml" in capsys.readouterr().out
    assert main(["--root", str(tmp_path)]) == 0
    assert (tmp_path / BASE_FILE).read_text() == (REPO / BASE_FILE).read_text()
    assert (tmp_path / SECURE_FILE).read_text() == (REPO / SECURE_FILE).read_text()
    assert main(["--root", str(tmp_path), "--check"]) == 0

    scenario = tmp_path / "deploy/scenarios/default.yaml"
    scenario.write_text(scenario.read_text().replace("--start-after, controller", "--start-after, driver"))
    assert main(["--root", str(tmp_path), "--check"]) == 1
    assert "out of date: docker-compose.yml" in capsys.readouterr().out


def test_a_scenario_it_cannot_express_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("services:\n  - name: router\n    module: services.router\n    args: ['${UNSET}']\n")
    result = subprocess.run([sys.executable, "-m", "services.launcher.compose", "--scenario", str(bad), "--check"],
                            capture_output=True, text=True, cwd=REPO, timeout=60)  # fmt: skip
    assert result.returncode == 2 and "cannot read scenario" in result.stderr and "UNSET" in result.stderr
