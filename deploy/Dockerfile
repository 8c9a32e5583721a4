# syntax=docker/dockerfile:1
# One image for the coordinator and the workers: `uop coordinator ...` / `uop worker ...`.
#   docker build -f deploy/Dockerfile -t uop-farm:0.1.0 .
FROM rust:1.95-slim-bookworm AS build
# protoc is not needed (protox compiles the .proto files in Rust); the image's C compiler
# (and cmake, its fallback) build aws-lc-rs, the TLS crypto of rustls.
RUN apt-get update \
 && apt-get install -y --no-install-recommends cmake \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked -p uop \
 && install -s -m 0755 target/release/uop /usr/local/bin/uop

FROM debian:bookworm-slim
# ca-certificates: S3 over https and coordinators with publicly trusted certificates.
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --gid 10001 uop \
 && useradd --uid 10001 --gid uop --no-create-home --shell /usr/sbin/nologin uop \
 && mkdir -p /var/lib/uop /data/out /data/meshes /scratch \
 && chown uop:uop /var/lib/uop /data/out /scratch
COPY --from=build /usr/local/bin/uop /usr/local/bin/uop
USER 10001:10001
ENV UOP_SCRATCH=/scratch
# gRPC, metrics, plain-text health (when --health-listen is given).
EXPOSE 50051 9090 8081
# Exec form: uop is PID 1 and gets SIGTERM itself (the worker then releases its lease).
ENTRYPOINT ["/usr/local/bin/uop"]
CMD ["--help"]
