#!/usr/bin/env bash
# Build a local base image for deploy/Dockerfile from Debian's archive, for Docker hosts that cannot pull from
# Docker Hub (this project's CI): Debian 12 minbase with python3 and python3-venv, made by mmdebstrap and
# `docker import`ed as pdnav-base:bookworm. /usr is merged by mmdebstrap's merged-usr hook (symlinks, as
# debootstrap and Debian's own images do) rather than by the usrmerge package, which would bring all of perl
# (47 MB) along; docs, man pages and locales go. The host's CA bundle goes in (and pip is told to use it), so TLS to
# the package registries works from inside a build where the host's network intercepts TLS.
#   bash scripts/docker-base.sh [TAG]        then: docker compose build --build-arg BASE_IMAGE=TAG
# The root file system is cached as a tarball in $PDNAV_DOCKER_CACHE (default /var/cache/pdnav-docker) and
# reused while this script and the host's CA bundle are unchanged, so a second run changes nothing.
set -euo pipefail
cd "$(dirname "$0")/.."
tag=${1:-pdnav-base:bookworm}
cache=${PDNAV_DOCKER_CACHE:-/var/cache/pdnav-docker}
bash scripts/system-deps.sh mmdebstrap
mkdir -p "$cache"
key=$(cat scripts/docker-base.sh /etc/ssl/certs/ca-certificates.crt | sha256sum | cut -c1-16)
rootfs="$cache/base-bookworm-$key.tar"
if [ ! -s "$rootfs" ]; then
  rm -f "$cache"/base-bookworm-*.tar
  mmdebstrap --quiet --format=tar --variant=minbase --include=python3,python3-venv,ca-certificates \
    --hook-dir=/usr/share/mmdebstrap/hooks/merged-usr \
    --customize-hook='copy-in /etc/ssl/certs/ca-certificates.crt /etc/ssl/certs' \
    --customize-hook='rm -rf "$1"/usr/share/doc/* "$1"/usr/share/man/* "$1"/usr/share/locale/*' \
    bookworm "$rootfs.part" http://deb.debian.org/debian
  mv "$rootfs.part" "$rootfs"
fi
# Imported again only when the root file system changed: a new import is a new image id, and every layer built
# on the old one would be rebuilt.
old=$(docker image inspect -f '{{.Id}} {{index .Config.Labels "pdnav.base"}}' "$tag" 2>/dev/null || true)
if [ "${old#* }" != "$key" ]; then
  docker import \
    --change "LABEL pdnav.base=$key" \
    --change 'ENV LANG=C.UTF-8 PIP_CERT=/etc/ssl/certs/ca-certificates.crt' \
    --change 'CMD ["python3"]' \
    "$rootfs" "$tag" >/dev/null
  [ -z "$old" ] || docker rmi "${old%% *}" >/dev/null 2>&1 || true  # the replaced import, unless still in use
fi
echo "$tag"
