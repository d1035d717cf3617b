# SM2ITH services image: one image, one service per container (`python -m services.<name>`).
#   docker build -f deploy/Dockerfile -t sm2ith .
#   docker build -f deploy/Dockerfile --build-arg EXTRAS=stretch -t sm2ith:stretch .   # a robot's driver
#   docker run --rm sm2ith                        # prints the launcher's help
#   docker compose --profile robot --profile sim --profile workstation up   # see docker-compose.yml
#
# Build arguments:
#   BASE_IMAGE  any Debian-like image with python3 (>= 3.10) and python3-venv; default python:3.11-slim.
#               Without a registry, build one from Debian packages (deploy/README.md, "Containers").
#   EXTRAS      pyproject.toml extras to install as well, comma-separated: stretch | ur | mocap |
#               hardware (default: none, the simulation). An extra pyproject.toml lacks fails the build.
#   PIP_CERT    CA bundle pip trusts, for a build behind a TLS-intercepting proxy: mount the host's
#               bundle into the build (podman build -v BUNDLE:BUNDLE:ro --build-arg PIP_CERT=BUNDLE).
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}

ARG EXTRAS=""
ARG PIP_CERT
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:$PATH

# Shared libraries the wheels take from the system (pinocchio's cmeel wheels: OpenMP, quadmath), then a
# venv: `python` is the same on every base image, and Debian's system pip refuses to install (PEP 668).
RUN apt-get update \
 && apt-get install -y --no-install-recommends libgomp1 libquadmath0 \
 && rm -rf /var/lib/apt/lists/* \
 && python3 -m venv /opt/venv

WORKDIR /app

# Dependencies first (cached layer), then the code. pip only warns about an unknown extra: fail instead.
COPY pyproject.toml README.md* ./
RUN mkdir -p schemas robots services sm2ith \
 && touch schemas/__init__.py robots/__init__.py services/__init__.py sm2ith/__init__.py \
 && spec="." && if [ -n "$EXTRAS" ]; then spec=".[$EXTRAS]"; fi \
 && echo "installing $spec" \
 && pip install "$spec" > /tmp/pip.log 2>&1; status=$?; cat /tmp/pip.log; [ "$status" -eq 0 ] \
 && if grep -q "does not provide the extra" /tmp/pip.log; then \
      echo "EXTRAS=$EXTRAS: pyproject.toml has no such extra" >&2; exit 1; fi \
 && pip uninstall -y sm2ith && rm /tmp/pip.log

COPY schemas/ schemas/
COPY robots/ robots/
COPY services/ services/
COPY sm2ith/ sm2ith/
COPY deploy/ deploy/
RUN pip install --no-deps -e .

# Zenoh: 7447/tcp (the router). Which config a container uses is set by SM2ITH_ZENOH_CONFIG.
EXPOSE 7447
ENV SM2ITH_ZENOH_CONFIG=/app/deploy/zenoh/local.json5

CMD ["python", "-m", "services.launcher", "--help"]
