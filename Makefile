# SM2ITH — the two commands a user needs: `make run` and `make test`.
# Both bootstrap .venv idempotently from nothing (the stamp is rebuilt when pyproject.toml changes).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.sm2ith-installed
ARGS   ?=

.PHONY: setup run test clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@$(PY) -m pip install -q --upgrade pip 2>&1 | grep -v "is ignored" || true
	$(PY) -m pip install -q -e '.[test]' 2>&1 | grep -v "is ignored" || true
	@$(PY) -c "import zenoh, casadi, pinocchio, filterpy, numpy, rerun, pydantic, mcap" \
	  || (echo "setup failed: a required package did not import" && exit 1)
	@touch $(STAMP)

# The full stack through the launcher (deploy/scenarios/default.yaml); leaves runs/<timestamp>/.
run: setup
	$(PY) -m services.evaluator.session deploy/scenarios/default.yaml $(ARGS)

test: setup
	$(PY) -m pytest -q $(ARGS)

# The paper's studies in simulation (python -m experiments): runs/experiments/<study>/{metrics.csv,*.png,report.md}.
#   make experiments            the full suite (hours on 2 cores)      make experiments QUICK=1   a few runs per study
#   make experiments ARGS="--study A C --jobs 2 --resume"
.PHONY: experiments
experiments: setup
	$(PY) -m experiments $(if $(QUICK),--quick) $(ARGS)

clean:
	rm -rf $(VENV) runs .pytest_cache

# Solver backends side by side (IPOPT reference vs the real-time SQP), then the fidelity benchmark (sm2ith, cvmm,
# react among RVO2 people, in process: runs/bench/fidelity.json); ARGS=--quick for a short run of both.
.PHONY: bench
bench: setup
	$(PY) -m bench.solver $(ARGS)
	$(PY) -m bench.fidelity $(filter --quick,$(ARGS))

# Soak: the full stack in lockstep for >= 10 simulated minutes, each service's RSS sampled (runs/soak/soak.json,
# soak.png); fails if a service grew >= 10 % after warm-up or crashed.  make soak ARGS="--quick" (1 minute)
.PHONY: soak
soak: setup
	$(PY) -m bench.soak $(ARGS)

# The container image for real (as root): builds deploy/Dockerfile with podman (a Debian base image made with
# debootstrap when no registry is reachable) and runs docker-compose.yml's router and driver as two containers
# talking over Zenoh. Minutes, so not in `make test` (numbers in deploy/README.md).
IMAGE_TOOLS := podman uidmap slirp4netns fuse-overlayfs runc netavark aardvark-dns containernetworking-plugins iptables debootstrap
.PHONY: test-images
test-images: setup
	@command -v podman >/dev/null && command -v debootstrap >/dev/null \
	  || (apt-get update -q && apt-get install -y -q --no-install-recommends $(IMAGE_TOOLS))
	SM2ITH_TEST_IMAGES=1 $(PY) -m pytest -q -s tests/deploy $(ARGS)

# The whole stack as two machines (as root): builds the image, runs docker-compose.yml's robot+sim and workstation
# profiles as two podman-compose projects on two isolated networks joined only through the router, a mission to the
# end, then a second one whose workstation link is cut and restored mid-mission (times printed; deploy/README.md).
.PHONY: compose-test
compose-test: setup
	@command -v podman >/dev/null && command -v debootstrap >/dev/null \
	  || (apt-get update -q && apt-get install -y -q --no-install-recommends $(IMAGE_TOOLS))
	@$(PY) -c "import podman_compose" 2>/dev/null || $(PY) -m pip install -q podman-compose 2>&1 | grep -v "is ignored" || true
	SM2ITH_TEST_COMPOSE=1 $(PY) -m pytest -q -s tests/deploy/test_compose_stack.py $(ARGS)
