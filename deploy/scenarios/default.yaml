# The full stack in simulation, what `make run` runs: a mission to completion, then a metrics summary.
# Default: the Ridgeback-UR10 picks and places the hat among two people (paper Fig. 6,
# deploy/scenes/fig6_ridgeback_2h.yaml), SM2ITH controller, lockstep (deterministic).
#   make run                                                   (python -m services.evaluator.session)
#   make run ARGS="--set SCENE=fig6_stretch_1h"                robot, humans: pick a scene (deploy/scenes/)
#   make run ARGS="--set METHOD=cvmm"                          sm2ith | cvmm | react | weighted
#   make run ARGS="--set BACKEND=ipopt"                        the solver: sqp (real time) | ipopt (the reference)
#   make run ARGS="--set MODE=realtime"                        lockstep | realtime (--set RATE=0.5: half speed)
#   make run ARGS="--set MISSION=random_pick_place_ridgeback_ur10"   a mission file instead of the scene's
#   make run ARGS="--set PREDICTOR=orca --set SEED=3 --without viz"
# It ends when the sequencer exits (mission done or failed). Each run leaves runs/<timestamp>/ with
# summary.json, logs/<service>.log, recording/*.mcap (recorder) and viz.rrd (viz).
# Directly through the launcher: python -m services.launcher deploy/scenarios/default.yaml --set RUN_DIR=runs/x
name: default
description: full simulated stack (${SCENE}, ${METHOD}, ${MODE}) over tcp/127.0.0.1:${ROUTER_PORT}
vars:
  ROUTER_PORT: "7447"
  ROBOT_ID: r1
  SCENE: fig6_ridgeback_2h
  MISSION: ""            # empty: the scene's mission
  METHOD: sm2ith
  BACKEND: sqp           # the controller's solver: sqp (real time, ~5x faster per step) | ipopt (the reference)
  MODE: lockstep
  PREDICTOR: cvmm        # cvmm | orca | none (desired velocities for the controller)
  SEED: "0"
  RATE: "1"              # real time: simulated seconds per wall second
  N: "10"                # controller horizon
  MAX_HUMANS: "2"        # people the controller plans with (nearest first)
  HUMAN_MARGIN: "0.1"    # m the plan's DT-CBF keeps beyond a person's cylinder: the tracker's 99 % position bound
                         # (the controller's default); the driver's separation monitor keeps its own distances
  WEIGHTS: "1,0.1"       # the weighted method's level weights, highest priority first (the paper's W_ee, W_base;
                         # the top one 1, as each lexicographic level's, against the same effort cost)
  MONITOR: "on"          # the driver's ISO/TS 15066 separation monitor (off: the paper's setting, no such layer)
  CV_GUARD: "0"          # the constant-velocity guard's stages (not in the paper; 0: off, auto: stopping time + 1)
  GRACE_S: "30"          # lockstep: wall seconds the world waits for an answer before advancing degraded
  STEPS: "0"             # stop the world after this many control periods (0: no limit)
  RUN_DIR: runs/latest   # the session folder (set by `make run`)
  CLOCK: sim             # the services' clock: sim (the world's) | real (hardware, no world)
  DRIVER_BACKEND: sim    # the driver's plant: sim | stretch | ridgeback_ur10 (hardware: run without the world)
  VIZ_WEB: "off"         # the viz's Rerun web viewer: off | on (ports 9090, gRPC 9876) | WEB:GRPC, e.g. 9090:9876
env:
  SM2ITH_ROBOT_ID: ${ROBOT_ID}
  SM2ITH_CONNECT: tcp/127.0.0.1:${ROUTER_PORT}
  SM2ITH_CLOCK: ${CLOCK}
services:
  - name: router
    module: services.router
    args: [--clock, real]
    env: {SM2ITH_LISTEN: "tcp/127.0.0.1:${ROUTER_PORT}"}   # wiring is env: docker-compose.yml sets its own
    ready_tcp: 127.0.0.1:${ROUTER_PORT}
    restart: {policy: on-failure, max_restarts: 3, backoff_s: 0.5}
  - name: evaluator
    module: services.evaluator
    args: [--out, "${RUN_DIR}", --scene, "${SCENE}", --label, "scene=${SCENE}", --label, "method=${METHOD}",
           --label, "mode=${MODE}", --label, "predictor=${PREDICTOR}", --label, "seed=${SEED}"]
    depends_on: [router]
    restart: {policy: on-failure, max_restarts: 3, backoff_s: 0.5}
  - name: recorder
    module: services.recorder
    args: [--out, "${RUN_DIR}/recording"]
    depends_on: [router]
    restart: {policy: on-failure, max_restarts: 3, backoff_s: 0.5}
  - name: viz
    module: services.viz
    args: [--save, "${RUN_DIR}/viz.rrd", --serve-web, "${VIZ_WEB}"]
    depends_on: [router]
    restart: {policy: on-failure, max_restarts: 3, backoff_s: 0.5}
  - name: driver
    module: services.driver
    args: [--scene, "${SCENE}", --backend, "${DRIVER_BACKEND}", --safety-monitor, "${MONITOR}"]
    depends_on: [router]
  - name: tracker
    module: services.tracker
    depends_on: [router]
    restart: {policy: on-failure, max_restarts: 3, backoff_s: 0.5}
  - name: predictor
    module: services.predictor
    args: [--model, "${PREDICTOR}", --horizon, "${N}"]
    depends_on: [router]
    restart: {policy: on-failure, max_restarts: 3, backoff_s: 0.5}
  - name: controller
    module: services.controller
    args: [--scene, "${SCENE}", --method, "${METHOD}", --backend, "${BACKEND}", "--${MODE}", --N, "${N}",
           --max-humans, "${MAX_HUMANS}", --human-margin, "${HUMAN_MARGIN}", --cv-guard, "${CV_GUARD}",
           --weights, "${WEIGHTS}", --wait-for, "tracker,predictor,sequencer"]
    depends_on: [router]
    restart: {policy: on-failure, max_restarts: 3, backoff_s: 0.5}
  - name: sequencer
    # the scene's own mission, or with --set MISSION=NAME the mission file deploy/missions/NAME.yaml
    command: [sh, -c, 'if [ -n "$0" ]; then exec "$1" -m services.sequencer --mission "$0";
                       else exec "$1" -m services.sequencer --scene "$2"; fi', "${MISSION}", "${PYTHON}", "${SCENE}"]
    depends_on: [router]
    exit_with: true
  - name: world
    module: services.world
    # real time: the people start walking once the controller has built its solvers (lockstep waits anyway)
    args: [--scene, "${SCENE}", "--${MODE}", --seed, "${SEED}", --rate, "${RATE}", --grace-s, "${GRACE_S}",
           --steps, "${STEPS}", --start-after, controller]
    depends_on: [router, evaluator, driver, tracker, predictor, controller, sequencer]
