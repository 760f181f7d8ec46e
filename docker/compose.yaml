# The daemon, a Dask scheduler and two workers. The daemon sends probing jobs to the
# scheduler (FLUXPROBE_DASK_SCHEDULER_ADDRESS); the simulated lab is used unless a config
# file in ./config names real devices (mount the USB bus for a real PicoHarp).
#   docker compose -f docker/compose.yaml up --build
#   docker compose -f docker/compose.yaml exec daemon fluxprobe token create --role admin --name me --data-dir /data
services:
  scheduler:
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--dashboard-address", ":8787"]
    ports: ["127.0.0.1:8787:8787"]  # the dashboard has no auth: host loopback only

  worker:
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["dask", "worker", "tcp://scheduler:8786", "--nthreads", "2", "--memory-limit", "8GiB"]
    depends_on: [scheduler]
    deploy: {replicas: 2}
    volumes: ["fluxprobe-data:/data"]

  daemon:
    build: {context: .., dockerfile: docker/Dockerfile}
    environment:
      FLUXPROBE_DASK_SCHEDULER_ADDRESS: tcp://scheduler:8786
      FLUXPROBE_DATA_DIR: /data
    ports: ["127.0.0.1:8765:8765"]  # plain HTTP: host loopback only (docs/deploy.md)
    depends_on: [scheduler, worker]
    volumes:
      - fluxprobe-data:/data
      - ./config:/config:ro
    # for a real PicoHarp 300 on USB:
    # devices: ["/dev/bus/usb:/dev/bus/usb"]

volumes:
  fluxprobe-data: {}
