# fluxprobe daemon / Dask worker image (CPU; OpenCL through PoCL from PyPI).
# Build from the repository root:  docker build -f docker/Dockerfile -t fluxprobe .
FROM python:3.11-slim

# libusb for pyusb (real TDCs), gcc for packages without wheels, tini as PID 1
RUN apt-get update \
 && apt-get install -y --no-install-recommends libusb-1.0-0 gcc tini \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/fluxprobe
COPY pyproject.toml README.md ./
COPY fluxprobe ./fluxprobe
COPY probing ./probing
COPY storage ./storage
COPY drivers ./drivers
COPY server ./server
COPY client ./client
COPY cli ./cli
RUN pip install --no-cache-dir '.[cluster]' \
 && useradd --create-home --uid 1000 fluxprobe \
 && mkdir -p /data && chown fluxprobe /data

USER fluxprobe
# 0.0.0.0 inside the container only, so the port can be published; publish it on the
# host's loopback, or behind TLS (docs/deploy.md)
ENV FLUXPROBE_DATA_DIR=/data \
    FLUXPROBE_HOST=0.0.0.0 \
    FLUXPROBE_PORT=8765
VOLUME ["/data"]
EXPOSE 8765
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s \
  CMD python -c "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8765/api/v1/health', timeout=4).status == 200 else 1)"
ENTRYPOINT ["tini", "--"]
CMD ["fluxprobe", "serve", "--data-dir", "/data", "--host", "0.0.0.0", "--port", "8765"]
