# fluxprobe daemon / Dask worker image (CPU; OpenCL through Debian's PoCL).
# Build from the repository root:  docker build -f docker/Dockerfile -t fluxprobe .
# The context is the whole checkout less .dockerignore; the wheel is built from it in a first
# stage and installed, with the pins of requirements/ci.txt, in the second.
# tests/packaging/test_docker_context.py builds that wheel from the same files and tries it.

FROM python:3.11-slim-bookworm AS wheel
WORKDIR /src
COPY . .
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels .

FROM python:3.11-slim-bookworm
# libusb for pyusb (real TDCs), Debian's PoCL (a CPU OpenCL that builds our kernels, with the
# ICD loader), gcc for packages without wheels on other architectures, tini as PID 1
RUN apt-get update \
 && apt-get install -y --no-install-recommends \
      libusb-1.0-0 pocl-opencl-icd ocl-icd-libopencl1 gcc tini \
 && rm -rf /var/lib/apt/lists/*
COPY --from=wheel /wheels /wheels
COPY requirements/ci.txt /tmp/constraints.txt
RUN pip install --no-cache-dir -c /tmp/constraints.txt "$(ls /wheels/*.whl)[cluster]" \
 && rm -rf /wheels /tmp/constraints.txt \
 && useradd --create-home --uid 1000 fluxprobe \
 && mkdir -p /data && chown fluxprobe /data

USER fluxprobe
WORKDIR /home/fluxprobe
# 0.0.0.0 inside the container only, so the port can be published; publish it on the
# host's loopback, or behind TLS (docs/deploy.md)
ENV FLUXPROBE_DATA_DIR=/data \
    FLUXPROBE_HOST=0.0.0.0 \
    FLUXPROBE_PORT=8765
VOLUME ["/data"]
EXPOSE 8765
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s \
  CMD ["python", "-c", "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8765/api/v1/health', timeout=4).status == 200 else 1)"]
ENTRYPOINT ["tini", "--"]
CMD ["fluxprobe", "serve", "--data-dir", "/data", "--host", "0.0.0.0", "--port", "8765"]
