# A coordinator and two workers on one host, to try the farm before the cluster:
#   UOP_TOKEN=$(openssl rand -hex 32) docker compose -f deploy/docker-compose.yaml up --build
# Meshes are read from ./meshes beside this file (override with UOP_MESHES=/path); the
# dataset lands in the `out` volume. Plain-text gRPC with the token: one host, no network
# between machines. For TLS, see deploy/README.md.
name: uop-farm

services:
  coordinator:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    image: uop-farm:0.1.0
    command:
      - coordinator
      - --meshes=/data/meshes
      - --out=/data/out
      - --state=/var/lib/uop/uop-job.redb
      - --shard-size=16
      - --listen=0.0.0.0:50051
      - --metrics-listen=0.0.0.0:9090
    environment:
      UOP_TOKEN: ${UOP_TOKEN:?set UOP_TOKEN to a long random string}
      RUST_LOG: info
    ports:
      - "127.0.0.1:50051:50051"
      - "127.0.0.1:9090:9090"
    volumes:
      - ${UOP_MESHES:-./meshes}:/data/meshes:ro
      - state:/var/lib/uop
      - out:/data/out
    healthcheck:
      test: ["CMD", "uop", "farm", "status", "http://127.0.0.1:50051"]
      interval: 5s
      timeout: 5s
      retries: 60
    stop_grace_period: 30s

  worker:
    image: uop-farm:0.1.0
    command:
      - worker
      - --coordinator=http://coordinator:50051
      - --threads=2
      - --scratch=/scratch
    environment:
      UOP_TOKEN: ${UOP_TOKEN:?set UOP_TOKEN to a long random string}
      RUST_LOG: info
    volumes:
      # A directory output is written by the workers: they share the coordinator's volume.
      - out:/data/out
    # Each worker its own scratch space (a shared one could see two attempts of one shard).
    tmpfs:
      - /scratch
    deploy:
      replicas: 2
      resources:
        limits:
          cpus: "2"
    depends_on:
      coordinator:
        condition: service_healthy
    # A worker exits 0 when the run is finished; restart only after a failure.
    restart: on-failure
    # SIGTERM: the worker stops at the next object and releases its lease.
    stop_grace_period: 120s

volumes:
  state:
  out:
