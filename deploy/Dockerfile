# One image for the coordinator and the workers: `uop coordinator ...` / `uop worker ...`.
#   docker build -f deploy/Dockerfile -t uop-farm:0.1.0 .
# Build with BuildKit (the default of current Docker; DOCKER_BUILDKIT=1 on 20.10): it builds
# only the stages the target needs. There is deliberately no `# syntax=` line: the builder's own
# Dockerfile frontend is used, so a build needs no registry beyond the base images.
#
# Two build arguments let the same runtime stage be built where no registry answers
# (deploy/test/build-image.sh does this):
#   BASE=IMAGE         the runtime base image [debian:bookworm-slim]; any Debian bookworm root
#                      file system, e.g. one made with debootstrap and `docker import`;
#   UOP_BINARY=context take a prebuilt `uop` from the root of the build context instead of
#                      compiling it in the rust stage [build]. The binary must be built for
#                      glibc <= 2.36 (Debian bookworm).
ARG BASE=debian:bookworm-slim
ARG UOP_BINARY=build

FROM rust:1.95-slim-bookworm AS uop-build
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

# A prebuilt binary from the build context (UOP_BINARY=context).
FROM scratch AS uop-context
COPY uop /usr/local/bin/uop

FROM uop-${UOP_BINARY} AS uop-binary

FROM ${BASE} AS runtime
# ca-certificates: S3 over https and coordinators with publicly trusted certificates. Installed
# only when the base lacks it, so a base that ships it builds with no network at all.
RUN if [ ! -s /etc/ssl/certs/ca-certificates.crt ]; then \
      apt-get update \
      && apt-get install -y --no-install-recommends ca-certificates \
      && rm -rf /var/lib/apt/lists/*; \
    fi \
 && groupadd --gid 10001 uop \
 && useradd --uid 10001 --gid uop --no-create-home --shell /usr/sbin/nologin uop \
 && mkdir -p /var/lib/uop /data/out /data/meshes /scratch \
 && chown uop:uop /var/lib/uop /data/out /scratch
COPY --from=uop-binary /usr/local/bin/uop /usr/local/bin/uop
USER 10001:10001
ENV UOP_SCRATCH=/scratch
# gRPC, metrics, plain-text health (when --health-listen is given).
EXPOSE 50051 9090 8081
# Exec form: uop is PID 1 and gets SIGTERM itself (the worker then releases its lease).
ENTRYPOINT ["/usr/local/bin/uop"]
CMD ["--help"]
