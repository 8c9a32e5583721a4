# A coordinator and two workers on one host, to try the farm before the cluster:
#   UOP_TOKEN=$(openssl rand -hex 32) docker compose -p uop-farm -f deploy/docker-compose.yaml up --build
# (docker-compose 1.29 alike: `docker-compose -p uop-farm -f ... up`.)
# Meshes are read from ./meshes beside this file (override with UOP_MESHES=/path), labelling
# parameters from ./params.toml (UOP_PARAMS=/path; the same file as the ConfigMap's); the
# dataset lands in the `out` volume. Plain-text gRPC with the token: one host, no network
# between machines. For TLS, see deploy/README.md. The containers run as the manifests' pods
# do: user 10001, read-only root file system, no capabilities, no privilege escalation.
# deploy/test/containers.sh brings this file up for real (with deploy/test/compose.s3.yaml
# for the S3 variant).

services:
  coordinator:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    image: ${UOP_IMAGE:-uop-farm:0.1.0}
    command:
      - coordinator
      - --meshes=/data/meshes
      - --out=${UOP_OUT:-/data/out}
      - --state=/var/lib/uop/uop-job.redb
      - --params=/etc/uop/config/params.toml
      - --shard-size=${UOP_SHARD_SIZE:-16}
      - --lease-secs=${UOP_LEASE_SECS:-60}
      - --listen=0.0.0.0:50051
      - --metrics-listen=0.0.0.0:9090
      - --health-listen=0.0.0.0:8081
      # The token in plain text is refused off loopback unless said to be meant: this network
      # is one host's, between its containers. Across machines, use TLS (deploy/README.md).
      - --insecure
    environment:
      UOP_TOKEN: ${UOP_TOKEN:?set UOP_TOKEN to a long random string}
      RUST_LOG: info
    ports:
      - "127.0.0.1:${UOP_GRPC_PORT:-50051}:50051"
      - "127.0.0.1:${UOP_METRICS_PORT:-9090}:9090"
      - "127.0.0.1:${UOP_HEALTH_PORT:-8081}:8081"
    volumes:
      - ${UOP_MESHES:-./meshes}:/data/meshes:ro
      - ${UOP_PARAMS:-./params.toml}:/etc/uop/config/params.toml:ro
      - state:/var/lib/uop
      - out:/data/out
    user: "10001:10001"
    read_only: true
    cap_drop: [ALL]
    security_opt: ["no-new-privileges:true"]
    # The Kubernetes readiness probe (deploy/k8s/coordinator.yaml): grpc.health.v1 for the
    # farm service on the plain-text health port.
    healthcheck:
      test: ["CMD", "uop", "farm", "health", "http://127.0.0.1:8081", "--service", "uop.farm.v1.Farm"]
      interval: 2s
      timeout: 5s
      retries: 150
    stop_grace_period: 30s

  worker:
    image: ${UOP_IMAGE:-uop-farm:0.1.0}
    command:
      - worker
      - --coordinator=http://coordinator:50051
      - --threads=${UOP_WORKER_THREADS:-2}
      - --scratch=/scratch
    environment:
      UOP_TOKEN: ${UOP_TOKEN:?set UOP_TOKEN to a long random string}
      RUST_LOG: info
    volumes:
      # A directory output is written by the workers: they share the coordinator's volume.
      - out:/data/out
    # Each worker its own scratch space (a shared one could see two attempts of one shard),
    # owned by the image's user (the root file system is read-only).
    tmpfs:
      - /scratch:uid=10001,gid=10001
    user: "10001:10001"
    read_only: true
    cap_drop: [ALL]
    security_opt: ["no-new-privileges:true"]
    deploy:
      replicas: 2
      resources:
        limits:
          cpus: "${UOP_WORKER_THREADS:-2}"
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
