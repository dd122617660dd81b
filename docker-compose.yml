# The pdnav demo as containers: a Zenoh router and one container per service, all on one compose network.
#   docker compose up --build                 # the demo: OpenCV's vtest.avi -> proposals -> detections -> tracks -> plan
#                                             # watch it at http://127.0.0.1:8765 (the viewer container)
#   docker compose up --scale proposal=2      # two ACF workers share the camera stream (see deploy/README.md)
# Every service is `pdnav serve <name> ...` from deploy/Dockerfile, a Zenoh client of the router `zenoh`
# (deploy/zenoh/client.json5 + PDNAV_ZENOH_CONNECT). The router's port 7447 is published on the docker host's
# loopback only (it takes plain TCP without authentication): a Zenoh client on the docker host can subscribe to
# pdnav/demo/tracks and pdnav/demo/robot/plan, or publish pdnav/demo/robot/goal, at tcp/127.0.0.1:7447. To
# open it to other hosts, use the secured router config (deploy/README.md, "Opening the compose router").
# tests/test_deploy_compose.py checks this file and runs each service's command as a local process.
name: pdnav

x-pdnav-service: &pdnav-service
  image: pdnav:latest
  build:
    context: .
    dockerfile: deploy/Dockerfile
  depends_on: [zenoh]
  restart: unless-stopped
  stop_grace_period: 15s
  environment:
    ZENOH_CONFIG: deploy/zenoh/client.json5
    PDNAV_ZENOH_MODE: client
    PDNAV_ZENOH_CONNECT: tcp/zenoh:7447
    PDNAV_SITE: demo

services:
  zenoh:
    # The router image's protocol must match the eclipse-zenoh Python package of the services (1.10.x).
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./deploy/zenoh/compose-router.json5:/etc/zenoh/router.json5:ro
    # Loopback only: publishing "7447:7447" would take unauthenticated traffic on every interface of the host.
    ports:
      - "127.0.0.1:7447:7447"
    restart: unless-stopped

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
      - "127.0.0.1:8765:8765"
