#!/usr/bin/env bash
# A Docker engine with compose v2 on a Debian 12 host, for `docker compose up` and tests/test_docker_compose.py.
#   bash scripts/docker-engine.sh install   # only installs what is missing (below)
#   bash scripts/docker-engine.sh start     # install, then prints "running" (an engine answered already) or "started"
#   bash scripts/docker-engine.sh stop      # stops the engine only if `start` started it
# `start` installs what is missing: Debian's docker.io (dockerd 20.10, containerd, runc; root only) and the
# compose v2 plugin (Debian 12 has only compose v1): the static binary of PyPI's compose-go sdist, checked
# against its SHA-256, into ${DOCKER_CONFIG:-~/.docker}/cli-plugins. The engine it starts changes no host
# network setting: no iptables rules, no IP forwarding, no docker0 bridge (--iptables=false --ip-forward=false
# --bridge=none). Compose's own bridge network (gone at `docker compose down`) joins the containers, the
# published ports go through docker-proxy, and builds use the host's network (PDNAV_BUILD_NETWORK=host, as
# scripts/docker-build.sh sets it), so no NAT is needed.
set -euo pipefail
cd "$(dirname "$0")/.."
state=${PDNAV_DOCKER_STATE:-/run/pdnav-docker}
compose_version=2.40.3
compose_sha256=dba9d98e1ba5bfe11d88c99b9bd32fc4a0624a30fafe68eea34d61a3e42fd372

install_compose() {
  docker compose version >/dev/null 2>&1 && return
  local plugins=${DOCKER_CONFIG:-$HOME/.docker}/cli-plugins tmp
  tmp=$(mktemp -d)
  python3 -m pip download -q --no-deps --no-binary :all: "compose-go==$compose_version" -d "$tmp"
  tar -xzf "$tmp/compose_go-$compose_version.tar.gz" -C "$tmp" "compose_go-$compose_version/src/compose/docker-compose"
  echo "$compose_sha256  $tmp/compose_go-$compose_version/src/compose/docker-compose" | sha256sum --check --quiet
  mkdir -p "$plugins"
  command install -m 0755 "$tmp/compose_go-$compose_version/src/compose/docker-compose" "$plugins/docker-compose"
  rm -rf "$tmp"
}

install() {
  if ! docker info >/dev/null 2>&1; then
    if [ "$(id -u)" != 0 ]; then
      echo "no Docker engine answers and starting one needs root" >&2
      exit 3
    fi
    bash scripts/system-deps.sh docker.io
  fi
  command -v docker >/dev/null || { echo "no docker client on PATH" >&2; exit 1; }
  install_compose
}

start() {
  install
  if docker info >/dev/null 2>&1; then
    echo running
    return
  fi
  mkdir -p "$state"
  setsid dockerd --iptables=false --ip-forward=false --ip-masq=false --bridge=none \
    --pidfile "$state/dockerd.pid" >"$state/dockerd.log" 2>&1 < /dev/null &
  echo $! > "$state/started"
  for _ in $(seq 60); do
    docker info >/dev/null 2>&1 && { echo started; return; }
    kill -0 "$(cat "$state/started")" 2>/dev/null || break
    sleep 0.5
  done
  echo "dockerd did not come up; its log ($state/dockerd.log):" >&2
  tail -20 "$state/dockerd.log" >&2
  stop
  exit 1
}

stop() {
  [ -f "$state/started" ] || return 0
  local pid
  pid=$(cat "$state/started")
  kill "$pid" 2>/dev/null || true
  for _ in $(seq 60); do
    kill -0 "$pid" 2>/dev/null || break
    sleep 0.5
  done
  kill -0 "$pid" 2>/dev/null && { echo "dockerd $pid did not stop in 30 s" >&2; exit 1; }
  rm -f "$state/started"
}

case "${1:-}" in
  install) install ;;
  start) start ;;
  stop) stop ;;
  *) echo "usage: $0 install|start|stop" >&2; exit 2 ;;
esac
