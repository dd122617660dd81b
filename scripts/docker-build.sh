#!/usr/bin/env bash
# Build the compose image (pdnav:latest, or $PDNAV_IMAGE) on a Docker host without Docker Hub or PyTorch's
# index, such as this project's CI: the base comes from Debian's archive (scripts/docker-base.sh) and torch from
# a local wheel folder, served to the build on the host's loopback. An ordinary Docker host needs none of this:
# `docker compose build` there uses python:3.11-slim, PyPI and PyTorch's CPU index.
#   bash scripts/docker-build.sh [docker compose build options]
# PDNAV_WHEELS: the wheel folder (default: pip's configured find-links, if it is a folder), served on
# 127.0.0.1:$PDNAV_WHEELS_PORT (default 38741);
# PDNAV_TORCH_INDEX: torch's index (default: none when the folder holds the torch wheel, else PyTorch's).
set -euo pipefail
cd "$(dirname "$0")/.."
base=$(bash scripts/docker-base.sh)
wheels=${PDNAV_WHEELS:-$(python3 -m pip config get global.find-links 2>/dev/null || true)}
args=(--build-arg "BASE_IMAGE=$base")
if [ -n "$wheels" ] && [ -d "$wheels" ]; then
  port=${PDNAV_WHEELS_PORT:-38741}  # fixed: the URL is a build argument, and a new one rebuilds the dependencies
  python3 -c 'import socket, sys; socket.create_server(("127.0.0.1", int(sys.argv[1])))' "$port" 2>/dev/null \
    || { echo "127.0.0.1:$port is taken: set PDNAV_WHEELS_PORT to a free port" >&2; exit 1; }
  python3 -m http.server --bind 127.0.0.1 --directory "$wheels" "$port" >/dev/null 2>&1 &
  trap "kill $!" EXIT
  python3 -c 'import sys, time, urllib.request as u
for _ in range(50):
    try: sys.exit(u.urlopen(sys.argv[1], timeout=1).close())
    except OSError: time.sleep(0.1)
sys.exit("wheel server did not answer")' "http://127.0.0.1:$port/"
  args+=(--build-arg "FIND_LINKS=http://127.0.0.1:$port/")
  compgen -G "$wheels/torch-2.13.0+cpu-*.whl" >/dev/null && args+=(--build-arg "TORCH_INDEX=${PDNAV_TORCH_INDEX:-}")
fi
PDNAV_BUILD_NETWORK=host docker compose build "${args[@]}" "$@"
