# The pdnav demo as containers: a Zenoh router and one container per service, all on one compose network, all
# from one image (pdnav:latest, deploy/Dockerfile), built once by the router service.
#   docker compose up --build                 # the demo, site "demo": OpenCV's vtest.avi -> proposals ->
#                                             # detections -> tracks -> plan; watch it at http://127.0.0.1:8765
#   docker compose up -d --scale proposal=2   # two ACF workers share the camera stream (see deploy/README.md)
#   python examples/outside_client.py --site demo    # tracks and a plan, from the docker host
# Every service is `pdnav serve <name> ...`, a Zenoh client of the router `zenoh` (deploy/zenoh/client.json5 +
# PDNAV_ZENOH_CONNECT). The router's port 7447 is published on the docker host's loopback only (it takes plain
# TCP without authentication): to open it to other hosts, use the secured configs (deploy/README.md, "Opening
# the compose router"). Hosts without Docker Hub build from a local base: bash scripts/docker-build.sh.
# tests/test_docker_compose.py builds and runs this file on a Docker engine; tests/test_deploy_compose.py checks
# it and runs each service's command as a local process.
name: pdnav

# Restarts: `always`, not `unless-stopped`, so that a crash that Docker itself delivered (`docker kill --signal
# SIGQUIT`, see deploy/README.md) is restarted too: Docker marks any `docker kill` as a manual stop, which
# `unless-stopped` obeys. `docker stop` / `docker compose stop` still stop for good (until the engine restarts).
# init: Docker's init (tini) is PID 1 and hands signals on, so the service is not PID 1, which the kernel shields
# from every signal it has no handler for. No core files in the containers.
x-pdnav-service: &pdnav-service
  image: ${PDNAV_IMAGE:-pdnav:latest}
  depends_on: [zenoh]
  restart: always
  init: true
  ulimits: { core: 0 }
  stop_grace_period: 15s
  environment:
    ZENOH_CONFIG: deploy/zenoh/client.json5
    PDNAV_ZENOH_MODE: client
    PDNAV_ZENOH_CONNECT: tcp/zenoh:7447
    PDNAV_SITE: demo

services:
  zenoh:
    # The project's router (deploy/zenoh_router.py: the eclipse-zenoh package of the services, in router mode),
    # so its protocol is always the services' (constraints.txt pins eclipse-zenoh). This service builds the
    # image every service runs; the build arguments (deploy/Dockerfile) default to PyPI, PyTorch's CPU index
    # and python:3.11-slim.
    image: ${PDNAV_IMAGE:-pdnav:latest}
    build:
      context: .
      dockerfile: deploy/Dockerfile
      network: ${PDNAV_BUILD_NETWORK:-default}
    entrypoint: [python, deploy/zenoh_router.py]
    command: [deploy/zenoh/compose-router.json5]
    # Loopback only: publishing "7447:7447" would take unauthenticated traffic on every interface of the host.
    ports:
      - "127.0.0.1:${PDNAV_ROUTER_PORT:-7447}:7447"
    restart: always
    init: true
    ulimits: { core: 0 }
    stop_grace_period: 15s

  ingest:
    <<: *pdnav-service
    # Real-time playback of the demo video, looped; frames start once the stages downstream are alive.
    command:
      - serve
      - ingest
      - /usr/share/doc/opencv-doc/examples/data/vtest.avi
      - --camera
      - cam0
      - --calibration
      - pdnav_core/data/demo/vtest_calibration.yaml
      - --loop
      - --wait-for
      - proposal,verifier,tracker

  proposal:
    <<: *pdnav-service
    # `--workers auto`: replicas (docker compose up --scale proposal=K) split each camera's frames among
    # themselves by liveliness membership, so none is processed twice.
    command: [serve, proposal, --workers, auto]

  verifier:
    <<: *pdnav-service
    command: [serve, verifier, --workers, auto]

  tracker:
    <<: *pdnav-service
    command: [serve, tracker, --calibration, pdnav_core/data/demo/vtest_calibration.yaml]

  planner:
    <<: *pdnav-service
    # The same start and goal as `pdnav run` (pdnav/pipeline.py DEMO_START, DEMO_GOAL).
    command: [serve, planner, --map, pdnav_core/data/demo/vtest_map.yaml, "--start=-2.5,-5.0,1.2", "--goal=8.0,12.0"]

  viewer:
    <<: *pdnav-service
    # The live page (pdnav serve viewer): frames with boxes and track ids, the floor map with tracks and the plan,
    # service stats, at http://127.0.0.1:8765/ on the docker host. It binds all interfaces inside the container so
    # the port can be published, and is published on the host's loopback only.
    command: [serve, viewer, --host, 0.0.0.0, --port, "8765", --map, pdnav_core/data/demo/vtest_map.yaml]
    ports:
      - "127.0.0.1:${PDNAV_VIEWER_PORT:-8765}:8765"
