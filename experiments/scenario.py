"""The scenario of an experiment run: ``deploy/scenarios/default.yaml`` with the controller's solver options.

``make run``'s scenario gives the controller ``--backend ${BACKEND}`` (the SQP by default) and builds every
standard solver before the first step. The experiments run the same services with:

- ``BACKEND`` set (default :data:`DEFAULT_BACKEND`, the SQP, about five times faster per step than IPOPT
  at the same solution quality, see ``runs/bench/solver.json``);
- ``--no-prebuild`` on the controller unless asked otherwise: a run needs one or two task hierarchies, the
  prebuild compiles four (about 25 s of every run's wall time); in lockstep the world waits for the first
  build (the scenario's ``GRACE_S``).

:func:`write_scenario` writes the derived file into a run's folder; the runner launches that one.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

from sm2ith.backends import available_backends

REPO = Path(__file__).resolve().parents[1]
BASE_SCENARIO = REPO / "deploy" / "scenarios" / "default.yaml"
DEFAULT_BACKEND = "sqp"
SCENARIO_FILE = "scenario.yaml"


def experiment_scenario(backend: str = DEFAULT_BACKEND, *, prebuild: bool = False,
                        base: Path = BASE_SCENARIO) -> dict[str, Any]:  # fmt: skip
    """``base`` (parsed) with ``BACKEND`` set (and ``--no-prebuild`` on its controller service)."""
    if backend not in available_backends():
        raise ValueError(f"backend {backend!r} is not available; choose from {', '.join(available_backends())}")
    data = copy.deepcopy(yaml.safe_load(base.read_text()))
    services = [s for s in data.get("services", []) if s.get("name") == "controller"]
    if len(services) != 1:
        raise ValueError(f"{base}: expected one service called 'controller', found {len(services)}")
    args = [str(a) for a in services[0].get("args", [])]
    backend_at = args.index("--backend") + 1 if "--backend" in args else len(args)
    if args[backend_at:backend_at + 1] != ["${BACKEND}"]:
        raise ValueError(f"{base}: the controller must take --backend ${{BACKEND}}; the experiments set BACKEND")
    services[0]["args"] = args + ([] if prebuild else ["--no-prebuild"])
    data.setdefault("vars", {})["BACKEND"] = backend
    data["description"] = f"{data.get('description', '')} [experiments: controller backend ${{BACKEND}}]"
    return data


def write_scenario(folder: Path, backend: str = DEFAULT_BACKEND, *, prebuild: bool = False) -> Path:
    """Write the run's scenario into ``folder``; its path."""
    path = folder / SCENARIO_FILE
    path.write_text(yaml.safe_dump(experiment_scenario(backend, prebuild=prebuild), sort_keys=False))
    return path
