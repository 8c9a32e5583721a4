#!/usr/bin/env bash
# Prepares the farm's container tests on a Debian machine with no container registry, and
# prints the image's tag (uop-farm:dev by default) on the last line of stdout:
#   - installs docker.io, docker-compose and debootstrap when they are missing (apt-get);
#   - starts dockerd when no daemon answers (in the background, log: $UOP_DOCKERD_LOG);
#   - makes the base images from Debian's packages with debootstrap (cached by tag):
#       uop-farm-base:bookworm         minbase + ca-certificates (the runtime stage's base)
#       uop-farm-base-python:bookworm  the same + python3 (the S3 server's base);
#   - builds deploy/Dockerfile's runtime stage on that base with a prebuilt `uop` and no
#     network (uop-farm:dev), and the S3 server's image (uop-farm-s3:dev: moto from PyPI,
#     installed here with pip and copied in).
#
# Environment:
#   UOP_BINARY   the uop binary to put in the image [built: cargo build --release -p uop];
#                CI passes its test build, $CARGO_TARGET_DIR/debug/uop.
#   UOP_IMAGE    the image's tag [uop-farm:dev]
#   UOP_MIRROR   Debian mirror [the first URI of /etc/apt/sources.list.d/debian.sources]
#   UOP_REBUILD_BASE=1  remake the base and S3 images even when their tags exist.
set -euo pipefail
cd "$(dirname "$0")/../.."

IMAGE="${UOP_IMAGE:-uop-farm:dev}"
BASE=uop-farm-base:bookworm
PYBASE=uop-farm-base-python:bookworm
S3_IMAGE="${UOP_S3_IMAGE:-uop-farm-s3:dev}"
CACHE="${UOP_CACHE:-$HOME/.cache/uop-farm}"
DOCKERD_LOG="${UOP_DOCKERD_LOG:-/var/log/uop-dockerd.log}"
say() { echo "build-image: $*" >&2; }
started=$SECONDS

as_root() {
  if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi
}

# 1. Packages.
missing=()
command -v dockerd >/dev/null || missing+=(docker.io)
command -v docker-compose >/dev/null || docker compose version >/dev/null 2>&1 || missing+=(docker-compose)
command -v debootstrap >/dev/null || missing+=(debootstrap)
if [ "${#missing[@]}" -gt 0 ]; then
  say "installing ${missing[*]}"
  as_root apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
    "${missing[@]}" >&2
fi

# 2. The daemon.
if ! docker info >/dev/null 2>&1; then
  say "starting dockerd (log: $DOCKERD_LOG)"
  as_root sh -c "setsid nohup dockerd >>'$DOCKERD_LOG' 2>&1 </dev/null &"
  for _ in $(seq 1 120); do
    docker info >/dev/null 2>&1 && break
    sleep 0.5
  done
  docker info >/dev/null 2>&1 || { tail -n 30 "$DOCKERD_LOG" >&2; say "dockerd did not answer in 60 s"; exit 1; }
fi

# The builder: BuildKit builds only the stages a target needs (the legacy builder would build
# the rust stage too, and pull its image). A docker client without buildx (the static client
# of 28.x) refuses DOCKER_BUILDKIT=1, so use Debian's 20.10 client, whose BuildKit is built in.
build() {
  if docker buildx version >/dev/null 2>&1; then
    docker buildx build --load "$@"
  elif [ -x /usr/bin/docker ]; then
    DOCKER_BUILDKIT=1 /usr/bin/docker build "$@"
  else
    DOCKER_BUILDKIT=1 docker build "$@"
  fi
}

has_image() { [ -z "${UOP_REBUILD_BASE:-}" ] && docker image inspect "$1" >/dev/null 2>&1; }

mirror() {
  if [ -n "${UOP_MIRROR:-}" ]; then echo "$UOP_MIRROR"; return; fi
  local m=""
  if [ -r /etc/apt/sources.list.d/debian.sources ]; then
    m=$(awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources)
  fi
  if [ -z "$m" ] && [ -r /etc/apt/sources.list ]; then
    m=$(awk '$1 == "deb" && $0 !~ /security/ {print $2; exit}' /etc/apt/sources.list)
  fi
  echo "${m:-http://deb.debian.org/debian}"
}

# 3. Base images from Debian's packages: one debootstrap, imported as the runtime base; then
# python3 added in a chroot (from the same mirror) and imported as the S3 server's base.
import_root() {
  local root=$1 tag=$2
  # Package lists, caches and logs are not part of an image.
  as_root rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/*.bin \
    "$root"/var/cache/apt/archives/*.deb "$root"/var/log/*.log "$root"/etc/resolv.conf
  as_root tar -C "$root" -c . | docker import - "$tag" >/dev/null
}
if has_image "$BASE" && has_image "$PYBASE"; then
  say "$BASE, $PYBASE: present"
else
  t0=$SECONDS
  root=$(mktemp -d)
  mkdir -p "$CACHE/debootstrap"
  say "$BASE: debootstrap --variant=minbase --include=ca-certificates bookworm $(mirror)"
  as_root debootstrap --variant=minbase --include=ca-certificates \
    --cache-dir="$CACHE/debootstrap" bookworm "$root" "$(mirror)" >&2
  import_root "$root" "$BASE"
  say "$BASE: made in $((SECONDS - t0)) s"
  t0=$SECONDS
  as_root cp /etc/resolv.conf "$root/etc/resolv.conf"
  as_root chroot "$root" apt-get update -qq
  as_root chroot "$root" env DEBIAN_FRONTEND=noninteractive \
    apt-get install -y -qq --no-install-recommends python3 >&2
  import_root "$root" "$PYBASE"
  as_root rm -rf "$root"
  say "$PYBASE: made in $((SECONDS - t0)) s"
fi

# 4. The project's image: the Dockerfile's runtime stage on that base, with a prebuilt binary.
ctx=$(mktemp -d)
trap 'rm -rf "$ctx"' EXIT
bin="${UOP_BINARY:-}"
if [ -z "$bin" ]; then
  say "no UOP_BINARY: building uop (cargo build --release --locked -p uop)"
  target="${CARGO_TARGET_DIR:-target}"
  cargo build --release --locked -p uop >&2
  bin="$target/release/uop"
fi
[ -x "$bin" ] || { say "$bin: no such executable"; exit 1; }
# Stripped: debug info is most of a test build's size.
if command -v strip >/dev/null; then
  strip -o "$ctx/uop" "$bin"
else
  cp "$bin" "$ctx/uop"
fi
chmod 0755 "$ctx/uop"
say "$IMAGE: runtime stage on $BASE with $bin (no network)"
build --network none --target runtime \
  --build-arg BASE="$BASE" --build-arg UOP_BINARY=context \
  -f deploy/Dockerfile -t "$IMAGE" "$ctx" >&2

# 5. The S3-compatible server: moto from PyPI, installed here for the base's Python (3.11,
# bookworm) and copied in, so its build needs no network either.
if has_image "$S3_IMAGE"; then
  say "$S3_IMAGE: present"
else
  s3ctx=$(mktemp -d)
  trap 'rm -rf "$ctx" "$s3ctx"' EXIT
  say "$S3_IMAGE: pip install --target 'moto[server]' (CPython 3.11 wheels)"
  python3 -m pip install --quiet --disable-pip-version-check --no-compile \
    --target "$s3ctx/moto" --only-binary=:all: --implementation cp --python-version 3.11 \
    --platform manylinux2014_x86_64 --platform manylinux_2_28_x86_64 --platform linux_x86_64 \
    'moto[server]' >&2
  cp deploy/test/s3.Dockerfile "$s3ctx/Dockerfile"
  build --network none --build-arg BASE="$PYBASE" -t "$S3_IMAGE" "$s3ctx" >&2
  rm -rf "$s3ctx"
fi

size=$(docker image inspect -f '{{.Size}}' "$IMAGE")
say "done in $((SECONDS - started)) s; $IMAGE is $((size / 1000000)) MB"
echo "$IMAGE"
