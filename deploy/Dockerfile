# The pdnav services image: one image, one service per container (docker-compose.yml picks the command).
#   docker build -f deploy/Dockerfile -t pdnav .        (build context: the repository root)
#   docker run --rm pdnav serve tracker --connect tcp/zenoh:7447 --zenoh-mode client
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# The demo video: Debian's opencv-doc ships OpenCV's vtest.avi. Only that file is unpacked from the package
# (slim images exclude /usr/share/doc from installs, and the rest of the package is HTML documentation).
RUN set -eux; \
    apt-get update; \
    cd /tmp; \
    apt-get download opencv-doc; \
    dpkg-deb --fsys-tarfile opencv-doc_*.deb | tar -x -C / ./usr/share/doc/opencv-doc/examples/data/vtest.avi; \
    rm -f opencv-doc_*.deb; \
    rm -rf /var/lib/apt/lists/*; \
    test -s /usr/share/doc/opencv-doc/examples/data/vtest.avi

# torch first, from the CPU-only index, so the project's torch==2.13.0 pin is met without a CUDA build.
RUN pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu

WORKDIR /app
COPY . /app
RUN pip install /app
# Commands run from /app, so the demo's relative paths (pdnav_core/data/demo/..., deploy/zenoh/...) resolve
# exactly as in a checkout.

ENTRYPOINT ["pdnav"]
CMD ["--help"]
