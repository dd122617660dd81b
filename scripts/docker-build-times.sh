#!/usr/bin/env bash
# The image's cold and warm build times and its size, as the README reports them (root, Debian 12, an engine
# from scripts/docker-engine.sh). DESTRUCTIVE for the engine's build cache: it empties it (docker builder prune)
# and the base cache (/var/cache/pdnav-docker) first, so that the first build is cold.
#   flock /tmp/pdnav-heavy.lock nice -n 5 bash scripts/docker-build-times.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export PDNAV_IMAGE=pdnav-times:latest
started=$(bash scripts/docker-engine.sh start)
docker rmi -f "$PDNAV_IMAGE" pdnav-base:bookworm >/dev/null 2>&1 || true
docker builder prune -af >/dev/null 2>&1
rm -rf "${PDNAV_DOCKER_CACHE:-/var/cache/pdnav-docker}"
# Every build is of the committed tree (a `git archive HEAD` copy), so that edits in the working tree do not
# count as a source change of the warm build.
src=$(mktemp -d)
trap 'rm -rf "$src"' EXIT
git archive HEAD | tar -x -C "$src"
build() { local t0=$SECONDS; bash "$src/scripts/docker-build.sh" >/dev/null 2>&1 || return 1; echo $((SECONDS - t0)); }
cold=$(build)
first=$(docker image inspect -f '{{.Id}}' "$PDNAV_IMAGE")  # untagged by the source change's build
warm=$(build)
echo "# a source change" >> "$src/pdnav/__init__.py"
changed=$(build)
size=$(docker image inspect -f '{{.Size}}' "$PDNAV_IMAGE")
echo "{\"cold_s\": $cold, \"warm_unchanged_s\": $warm, \"warm_source_change_s\": $changed, \"image_bytes\": $size}"
docker rmi "$PDNAV_IMAGE" "$first" >/dev/null
if [ "$started" = started ]; then bash scripts/docker-engine.sh stop; fi
