# The daemon, a Dask scheduler, two workers and an S3-compatible object store (MinIO).
# The workers share nothing with the daemon but the network and the store: no volume is
# shared. Job inputs are staged to s3://fluxprobe/jobs, results come back from there
# (docs/deploy.md). Credentials come from the environment (an .env file beside this one,
# never committed):
#   FLUXPROBE_S3_KEY=...  FLUXPROBE_S3_SECRET=...   (at least 8 and 16 characters)
#   docker compose -f docker/compose.yaml up --build
#   docker compose -f docker/compose.yaml exec daemon fluxprobe token create --role admin --name me --data-dir /data
# Cluster traffic is plain TCP on compose's private network (not published); across
# machines use TLS (docs/deploy.md).
x-s3-credentials: &s3-credentials
  AWS_ACCESS_KEY_ID: ${FLUXPROBE_S3_KEY:?set FLUXPROBE_S3_KEY in .env}
  AWS_SECRET_ACCESS_KEY: ${FLUXPROBE_S3_SECRET:?set FLUXPROBE_S3_SECRET in .env}
  AWS_DEFAULT_REGION: us-east-1

services:
  minio:
    image: minio/minio  # pin the release you validated
    command: ["server", "/data", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: ${FLUXPROBE_S3_KEY:?set FLUXPROBE_S3_KEY in .env}
      MINIO_ROOT_PASSWORD: ${FLUXPROBE_S3_SECRET:?set FLUXPROBE_S3_SECRET in .env}
    ports: ["127.0.0.1:9001:9001"]  # the MinIO console: host loopback only
    volumes: ["object-store:/data"]

  bucket:  # creates the bucket once, then exits
    image: minio/mc
    depends_on: [minio]
    environment: *s3-credentials
    entrypoint: ["sh", "-c", "until mc alias set s3 http://minio:9000 \"$$AWS_ACCESS_KEY_ID\" \"$$AWS_SECRET_ACCESS_KEY\"; do sleep 1; done && mc mb -p s3/fluxprobe"]

  scheduler:
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--dashboard-address", ":8787"]
    ports: ["127.0.0.1:8787:8787"]  # the dashboard has no auth: host loopback only

  worker:
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["dask", "worker", "tcp://scheduler:8786", "--nthreads", "2", "--memory-limit", "8GiB", "--preload", "fluxprobe.server.tasks", "--local-directory", "/tmp/dask"]
    environment: *s3-credentials
    depends_on: [scheduler, bucket]
    deploy: {replicas: 2}

  daemon:
    build: {context: .., dockerfile: docker/Dockerfile}
    environment:
      <<: *s3-credentials
      FLUXPROBE_DASK_SCHEDULER_ADDRESS: tcp://scheduler:8786
      FLUXPROBE_DASK_ALLOW_PLAINTEXT: "true"  # compose's private network only
      FLUXPROBE_JOB_STORE_URL: s3://fluxprobe/jobs
      FLUXPROBE_JOB_STORE_OPTIONS: '{"endpoint_url": "http://minio:9000"}'
      FLUXPROBE_DATA_DIR: /data
    ports: ["127.0.0.1:8765:8765"]  # plain HTTP: host loopback only (docs/deploy.md)
    depends_on: [scheduler, worker, bucket]
    volumes:
      - daemon-data:/data  # the daemon's own: no worker mounts it
      - ./config:/config:ro
    # for a real PicoHarp 300 on USB:
    # devices: ["/dev/bus/usb:/dev/bus/usb"]

volumes:
  daemon-data: {}
  object-store: {}
