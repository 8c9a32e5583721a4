#!/usr/bin/env bash
# shellcheck disable=SC2317 # functions called by name (case_*) or through wait_until
# The farm in real containers: deploy/docker-compose.yaml brought up for real, and the faults of
# an operator's cluster (killed workers and coordinator, partitions, rolling restarts, a worker
# whose output is not the coordinator's), on docker networks these tests create.
#
#   deploy/test/build-image.sh                       # once: docker, base images, uop-farm:dev
#   UOP_BINARY=target/debug/uop deploy/test/containers.sh [CASE...]
#
# Each case runs under `timeout` (UOP_CASE_TIMEOUT, default 240 s) in a process of its own
# whose traps remove its containers, networks and volumes whatever happens; the parent removes
# whatever is left by label afterwards. Without a docker daemon or the image the tests skip,
# saying how to run them; with UOP_REQUIRE_DOCKER=1 (CI) that is a failure. Figures measured on
# the way are printed as `figure: NAME = VALUE` lines (deploy/README.md quotes them).
#
# Environment: UOP_BINARY (the host's uop, for `uop dataset verify` and synth) [target/debug/uop,
# else uop on PATH]; UOP_IMAGE [uop-farm:dev]; UOP_S3_IMAGE [uop-farm-s3:dev];
# UOP_MESH_COUNT [24].
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
SELF="$ROOT/deploy/test/containers.sh"
export IMAGE="${UOP_IMAGE:-uop-farm:dev}"
export UOP_IMAGE="$IMAGE"
export S3_IMAGE="${UOP_S3_IMAGE:-uop-farm-s3:dev}"
CASE_TIMEOUT="${UOP_CASE_TIMEOUT:-240}"
ALL_CASES=(compose-dir compose-s3 node-loss partition-worker partition-coordinator rolling-restart unshared-output)

say() { echo "containers: $*" >&2; }

howto() {
  cat >&2 <<'EOF'
  To run the container tests: deploy/test/build-image.sh (installs docker.io, docker-compose and
  debootstrap, starts dockerd, builds uop-farm:dev), then
  UOP_BINARY=$CARGO_TARGET_DIR/debug/uop deploy/test/containers.sh
EOF
}

skip_or_fail() {
  if [ -n "${UOP_REQUIRE_DOCKER:-}" ]; then
    say "$1, and UOP_REQUIRE_DOCKER is set: failing"
    howto
    exit 1
  fi
  echo "skipping: container tests: $1" >&2
  howto
  exit 0
}

# ---------------------------------------------------------------------------------------------
# Helpers of one case (run in the child process).

UOP_TOKEN="${UOP_TOKEN:-uop-container-test-token}"
export UOP_TOKEN

host_uop() { "$UOP" "$@"; }

compose_cmd() {
  if docker compose version >/dev/null 2>&1; then
    docker compose "$@"
  else
    docker-compose "$@"
  fi
}

# The case's compose project (files: the deploy file, plus overrides named in COMPOSE_EXTRA).
compose() {
  local files=(-f "$ROOT/deploy/docker-compose.yaml")
  local f
  for f in ${COMPOSE_EXTRA:-}; do files+=(-f "$f"); done
  compose_cmd -p "$P" "${files[@]}" "$@"
}

free_port() {
  python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

now() { date +%s.%N; }
elapsed() { python3 -c "import sys; print(f'{float(sys.argv[2]) - float(sys.argv[1]):.1f}')" "$1" "$2"; }

# `python3 -c` on a JSON document on stdin, bound to d: prints the expression.
js() { python3 -c "import json,sys; d=json.load(sys.stdin); print(eval(sys.argv[1]))" "$1"; }

# Container logs without colour codes (with docker's timestamps when asked: logs -t).
logs() { docker logs "$@" 2>&1 | sed 's/\x1b\[[0-9;]*m//g'; }

# The coordinator's status as JSON, asked from inside its container (no published port, and it
# answers there while the container is cut off from every network).
status() { docker exec "$COORD" uop farm status http://127.0.0.1:50051 --json 2>/dev/null; }

# wait_until DESC SECONDS COMMAND...: polls COMMAND every 0.3 s.
wait_until() {
  local what=$1 limit=$2 start=$SECONDS
  shift 2
  until "$@" >/dev/null 2>&1; do
    if [ $((SECONDS - start)) -ge "$limit" ]; then
      say "timed out after ${limit} s waiting for $what"
      return 1
    fi
    sleep 0.3
  done
}

# The status holds: `st 'd["finished"]'` exits 0 when the expression is true.
st() { status | python3 -c "import json,sys; d=json.load(sys.stdin); sys.exit(0 if eval(sys.argv[1]) else 1)" "$1"; }

# expect COMMAND...: the command succeeds, else the case fails naming it.
expect() {
  "$@" >/dev/null 2>&1 || fail "expected to succeed: $*"
}

# expect_eq ACTUAL WANTED WHAT
expect_eq() {
  [ "$1" = "$2" ] || fail "$3: got '$1', want '$2'"
}

# refuse COMMAND...: the command fails, else the case fails naming it.
refuse() {
  if "$@" >/dev/null 2>&1; then fail "expected to fail: $*"; fi
}

fail() {
  say "FAILED: $*"
  exit 1
}

# Meshes for the run (`uop synth`) and fast labelling parameters.
# prepare [N]: N meshes [UOP_MESH_COUNT, 24] (cases with many events ask for more, so that the
# run outlasts them).
prepare() {
  MESHES_N=${1:-$MESHES_N}
  host_uop synth --out "$WORK/meshes" --count "$MESHES_N" --seed 23 >/dev/null
  chmod -R a+rX "$WORK/meshes"
  cat >"$WORK/params.toml" <<'EOF'
# Fast labelling for the container tests: fewer drops and surface points than the defaults.
seed = 0
drops = 48
surface_points = 500
EOF
  chmod a+r "$WORK/params.toml"
}

# The container flags the manifests' securityContext asks for.
HARDEN=(--read-only --user 10001:10001 --cap-drop ALL --security-opt no-new-privileges:true)

net_up() {
  NET="$P-net"
  docker network create --label "uop-test=$P" "$NET" >/dev/null
  docker volume create --label "uop-test=$P" "$P-state" >/dev/null
  docker volume create --label "uop-test=$P" "$P-out" >/dev/null
}

# run_coordinator FLAGS...: the coordinator as deploy/docker-compose.yaml runs it, by docker run.
run_coordinator() {
  COORD="$P-coordinator"
  docker run -d --name "$COORD" --label "uop-test=$P" --network "$NET" \
    --network-alias coordinator "${HARDEN[@]}" \
    -e UOP_TOKEN -e RUST_LOG=info -e NO_COLOR=1 \
    -v "$WORK/meshes:/data/meshes:ro" -v "$WORK/params.toml:/etc/uop/config/params.toml:ro" \
    -v "$P-state:/var/lib/uop" -v "$P-out:/data/out" \
    "$IMAGE" coordinator --meshes=/data/meshes --out=/data/out \
    --state=/var/lib/uop/uop-job.redb --params=/etc/uop/config/params.toml \
    --listen=0.0.0.0:50051 --metrics-listen=0.0.0.0:9090 --health-listen=0.0.0.0:8081 \
    --insecure "$@" >/dev/null
  wait_until "the coordinator to serve" 60 \
    docker exec "$COORD" uop farm health http://127.0.0.1:8081 --service uop.farm.v1.Farm
}

# run_worker NAME [OUT_VOLUME]: one worker (one thread) as the compose file runs it.
run_worker() {
  local name=$1 out=${2:-$P-out}
  docker run -d --name "$P-$name" --label "uop-test=$P" --network "$NET" "${HARDEN[@]}" \
    --tmpfs /scratch:uid=10001,gid=10001 -v "$out:/data/out" \
    -e UOP_TOKEN -e RUST_LOG=info -e NO_COLOR=1 -e "UOP_WORKER_NAME=$name" \
    "$IMAGE" worker --coordinator=http://coordinator:50051 --threads=1 --scratch=/scratch \
    >/dev/null
}

# The shard a worker container is working on now (its last "working on shard" with no
# "committed"/"released"/"dropped" after it), or nothing.
current_shard() {
  logs "$1" | awk '
    /working on shard/ { match($0, /shard=[0-9]+/); s = substr($0, RSTART + 6, RLENGTH - 6); next }
    /committed|released|dropped|completion refused|lease lost|fault of this worker/ { s = "" }
    END { if (s != "") print s }'
}

# The worker's id at the coordinator (from its "registered" line).
worker_id() {
  logs "$1" | grep -o 'registered worker=[^ ]*' | tail -n 1 | cut -d= -f2
}

# The first of these running worker containers that is mid-shard: prints "CONTAINER SHARD".
busy_worker() {
  local c s
  for c in "$@"; do
    [ "$(docker inspect -f '{{.State.Running}}' "$c" 2>/dev/null)" = true ] || continue
    s=$(current_shard "$c")
    if [ -n "$s" ]; then
      echo "$c $s"
      return 0
    fi
  done
  return 1
}

# Docker's timestamp (seconds since the epoch) of the first coordinator log line matching the
# extended regex, after time T.
log_time_after() {
  local t=$1 re=$2
  logs -t "$COORD" | python3 -c '
import sys, datetime, re
t, pat = float(sys.argv[1]), re.compile(sys.argv[2])
for line in sys.stdin:
    stamp, _, rest = line.partition(" ")
    try:
        d = datetime.datetime.fromisoformat(stamp[:26].rstrip("Z") + "+00:00")
    except ValueError:
        continue
    if d.timestamp() > t and pat.search(rest):
        print(f"{d.timestamp():.3f}")
        break
' "$t" "$re"
}

# Copies the coordinator's output volume to DIR on the host (via a throw-away container).
copy_out() {
  local dir=$1 c
  c=$(docker create --label "uop-test=$P" -v "$P-out:/data/out" "$IMAGE")
  docker cp "$c:/data/out" "$dir"
  docker rm "$c" >/dev/null
}

# Every mesh exactly once, read from the host: `uop dataset verify`, `uop dataset cat` per
# shard, and the Python reader (python/).
verify_dataset() {
  local dir=$1 n=$2
  host_uop dataset verify "$dir" >&2 || fail "uop dataset verify $dir"
  local shard ids="$WORK/ids.txt"
  : >"$ids"
  for shard in "$dir"/*.mcap; do
    host_uop dataset cat "$shard" --topic annotation |
      python3 -c 'import json, sys; [print(json.loads(l)["object_id"]) for l in sys.stdin if l.strip()]' \
        >>"$ids" || fail "uop dataset cat $shard"
  done
  local total unique
  total=$(wc -l <"$ids")
  unique=$(sort -u "$ids" | wc -l)
  if [ "$total" -ne "$n" ] || [ "$unique" -ne "$n" ]; then
    fail "uop dataset cat: $total objects, $unique distinct, of $n"
  fi
  local py=(python3)
  if ! python3 -c 'import uop_dataset' 2>/dev/null; then
    py=(env "PYTHONPATH=$ROOT/python" python3)
  fi
  "${py[@]}" - "$dir" "$n" <<'EOF' || fail "the Python reader on $dir"
import collections, sys
import uop_dataset
ds = uop_dataset.open_dataset(sys.argv[1])
ds.verify_checksums()
seen = collections.Counter(a.object_id for a in ds.annotations())
want = int(sys.argv[2])
twice = [k for k, v in seen.items() if v != 1]
assert len(seen) == want and not twice, f"{len(seen)} objects of {want}; more than once: {twice}"
print(f"python reader: {len(seen)} objects, each once, checksums match", file=sys.stderr)
EOF
}

# At the end of a docker-run case: finished, nothing quarantined, every mesh once.
finish_and_verify() {
  wait_until "the run to finish" 180 st 'd["finished"]' || {
    status >&2 || true
    fail "the run did not finish"
  }
  st 'd["shards"]["quarantined"] == 0' || fail "quarantined shards: $(status)"
  copy_out "$WORK/out"
  verify_dataset "$WORK/out" "$MESHES_N"
}

# leased_again T SHARD: the coordinator logged a lease of SHARD after T.
leased_again() { [ -n "$(log_time_after "$1" "leased .*shard=$2 ")" ]; }

container_running() { [ "$(docker inspect -f '{{.State.Running}}' "$1" 2>/dev/null)" = true ]; }
container_stopped() { ! container_running "$1"; }

cleanup() {
  local rc=$?
  set +e
  if [ "$rc" -ne 0 ]; then
    local c
    for c in $(docker ps -aq --filter "label=uop-test=$P") \
      $(docker ps -aq --filter "label=com.docker.compose.project=$P"); do
      echo "----- $(docker inspect -f '{{.Name}}' "$c"), last 30 log lines" >&2
      logs "$c" | tail -n 30 >&2
    done
  fi
  remove_all "$P"
  rm -rf "$WORK"
  exit "$rc"
}

# Removes every container, network and volume of project P (by the labels the cases set).
remove_all() {
  local p=$1 ids
  if [ -n "${COMPOSE_USED:-}" ]; then
    compose down -v --remove-orphans -t 1 >/dev/null 2>&1
  fi
  for label in "uop-test=$p" "com.docker.compose.project=$p"; do
    ids=$(docker ps -aq --filter "label=$label")
    # shellcheck disable=SC2086 # a list of ids
    [ -z "$ids" ] || docker rm -f $ids >/dev/null 2>&1
    ids=$(docker network ls -q --filter "label=$label")
    # shellcheck disable=SC2086
    [ -z "$ids" ] || docker network rm $ids >/dev/null 2>&1
    ids=$(docker volume ls -q --filter "label=$label")
    # shellcheck disable=SC2086
    [ -z "$ids" ] || docker volume rm -f $ids >/dev/null 2>&1
  done
  return 0
}

# ---------------------------------------------------------------------------------------------
# The cases.

# The compose file for real: coordinator, three workers, output on the shared volume. Also the
# probes deploy/k8s declares and the hardening its securityContext asks for, on the running
# containers, and the image's user, entrypoint, environment and ports.
case_compose_dir() {
  # Enough meshes that the run outlasts the checks made on its running containers (72 once
  # finished within 8 s of the first lease, and a worker had exited before its `docker exec`).
  prepare $((MESHES_N * 16))
  COMPOSE_USED=1
  export UOP_MESHES="$WORK/meshes" UOP_PARAMS="$WORK/params.toml" UOP_WORKER_THREADS=1
  export UOP_GRPC_PORT UOP_METRICS_PORT UOP_HEALTH_PORT UOP_SHARD_SIZE=4 UOP_LEASE_SECS=10
  UOP_GRPC_PORT=$(free_port) UOP_METRICS_PORT=$(free_port) UOP_HEALTH_PORT=$(free_port)
  local t0 t1
  t0=$(now)
  compose up -d --no-build --scale worker=3 >&2
  COORD=$(compose ps -q coordinator)
  wait_until "the first lease" 60 st 'd["shards"]["leased"] + d["shards"]["done"] > 0' ||
    fail "no lease"
  t1=$(now)
  echo "figure: up-to-first-lease = $(elapsed "$t0" "$t1") s (compose up -d --scale worker=3)"
  local workers c p
  workers=$(compose ps -q worker)
  expect_eq "$(echo "$workers" | wc -l)" 3 "worker containers"

  # The image as the Dockerfile's runtime stage makes it.
  expect_eq "$(docker image inspect -f '{{.Config.User}}' "$IMAGE")" 10001:10001 "image user"
  expect_eq "$(docker image inspect -f '{{json .Config.Entrypoint}}' "$IMAGE")" '["/usr/local/bin/uop"]' "entrypoint"
  docker image inspect -f '{{json .Config.Env}}' "$IMAGE" | grep -q UOP_SCRATCH=/scratch ||
    fail "image environment lacks UOP_SCRATCH=/scratch"
  for p in 50051 9090 8081; do
    docker image inspect -f '{{json .Config.ExposedPorts}}' "$IMAGE" | grep -q "\"$p/tcp\"" ||
      fail "image does not expose $p"
  done

  # Hardening of every running container: non-root, read-only root, no capabilities.
  for c in $COORD $workers; do
    expect_eq "$(docker inspect -f '{{.Config.User}} {{.HostConfig.ReadonlyRootfs}} {{json .HostConfig.CapDrop}}' "$c")" \
      '10001:10001 true ["ALL"]' "$c: user, read-only root, capabilities"
    expect_eq "$(docker exec "$c" id -u)" 10001 "$c: uid"
    refuse docker exec "$c" sh -c 'echo x > /usr/local/bin/probe'
    refuse docker exec "$c" sh -c 'echo x > /etc/probe'
  done
  for c in $workers; do
    expect docker exec "$c" sh -c 'echo x > /scratch/.probe && rm /scratch/.probe'
  done

  # The probes deploy/k8s/coordinator.yaml declares: gRPC health on the plain-text port (startup
  # and liveness: the server; readiness: uop.farm.v1.Farm), from inside the container as the
  # kubelet would, and through the published port; the compose healthcheck is the readiness one.
  expect docker exec "$COORD" uop farm health http://127.0.0.1:8081
  expect docker exec "$COORD" uop farm health http://127.0.0.1:8081 --service uop.farm.v1.Farm
  expect host_uop farm health "http://127.0.0.1:$UOP_HEALTH_PORT"
  expect host_uop farm health "http://127.0.0.1:$UOP_HEALTH_PORT" --service uop.farm.v1.Farm
  refuse host_uop farm health "http://127.0.0.1:$UOP_HEALTH_PORT" --service no.such.Service
  # The health port serves nothing else.
  refuse host_uop farm status "http://127.0.0.1:$UOP_HEALTH_PORT"
  expect_eq "$(docker inspect -f '{{.State.Health.Status}}' "$COORD")" healthy "compose healthcheck"
  # Metrics (what Prometheus scrapes) and /healthz.
  expect python3 -c "import urllib.request as u; assert b'uop_shards' in u.urlopen('http://127.0.0.1:$UOP_METRICS_PORT/metrics', timeout=5).read()"
  expect python3 -c "import urllib.request as u; assert u.urlopen('http://127.0.0.1:$UOP_METRICS_PORT/healthz', timeout=5).status == 200"
  # The farm on the published gRPC port: with the token, and not with another.
  expect host_uop farm status "http://127.0.0.1:$UOP_GRPC_PORT"
  refuse host_uop farm status "http://127.0.0.1:$UOP_GRPC_PORT" --token wrong

  wait_until "the run to finish" 180 st 'd["finished"]' || fail "the run did not finish: $(status)"
  st 'd["shards"]["quarantined"] == 0' || fail "quarantined shards: $(status)"
  # Workers exit 0 when the run is finished (and are not restarted).
  for c in $workers; do
    wait_until "$c to exit" 30 container_stopped "$c" || fail "$c still running"
    expect_eq "$(docker inspect -f '{{.State.ExitCode}}' "$c")" 0 "$c exit code"
  done
  echo "figure: compose-dir-run = $(elapsed "$t0" "$(now)") s ($MESHES_N meshes, 3 workers x 1 thread)"
  docker cp "$COORD:/data/out" "$WORK/out"
  verify_dataset "$WORK/out" "$MESHES_N"
}

# The compose file with the output on an S3-compatible server in a container of its own.
case_compose_s3() {
  prepare
  COMPOSE_USED=1
  COMPOSE_EXTRA="$ROOT/deploy/test/compose.s3.yaml"
  export UOP_MESHES="$WORK/meshes" UOP_PARAMS="$WORK/params.toml" UOP_WORKER_THREADS=1
  export UOP_GRPC_PORT UOP_METRICS_PORT UOP_HEALTH_PORT UOP_S3_PORT UOP_SHARD_SIZE=4
  export UOP_OUT=s3://uop/run-1 UOP_S3_IMAGE="$S3_IMAGE"
  UOP_GRPC_PORT=$(free_port) UOP_METRICS_PORT=$(free_port) UOP_HEALTH_PORT=$(free_port)
  UOP_S3_PORT=$(free_port)
  local t0
  t0=$(now)
  compose up -d --no-build s3 >&2
  wait_until "the S3 server" 60 python3 -c "
import urllib.request as u
u.urlopen(u.Request('http://127.0.0.1:$UOP_S3_PORT/uop', method='PUT'), timeout=2)" ||
    fail "the S3 server did not answer"
  compose up -d --no-build --scale worker=3 >&2
  COORD=$(compose ps -q coordinator)
  wait_until "the run to finish" 180 st 'd["finished"]' || fail "the run did not finish: $(status)"
  st 'd["shards"]["quarantined"] == 0' || fail "quarantined shards: $(status)"
  st 'd["output"] == "s3://uop/run-1"' || fail "output: $(status)"
  echo "figure: compose-s3-run = $(elapsed "$t0" "$(now)") s ($MESHES_N meshes, 3 workers x 1 thread)"
  # Read the bucket back from the host and check it as a dataset.
  mkdir -p "$WORK/s3"
  python3 - "http://127.0.0.1:$UOP_S3_PORT" "$WORK/s3" <<'EOF' || fail "downloading the bucket"
import sys, boto3
s3 = boto3.client("s3", endpoint_url=sys.argv[1], region_name="us-east-1",
                  aws_access_key_id="test", aws_secret_access_key="test")
keys = [o["Key"] for o in s3.list_objects_v2(Bucket="uop", Prefix="run-1/").get("Contents", [])]
# The run's whole record: its failures, its dataset card and its manifest.
for name in ("manifest.json", "failures.json", "README.md"):
    assert any(k.endswith("/" + name) for k in keys), (name, keys)
for k in keys:
    s3.download_file("uop", k, f"{sys.argv[2]}/{k.split('/')[-1]}")
print(f"downloaded {len(keys)} objects from the bucket", file=sys.stderr)
EOF
  verify_dataset "$WORK/s3" "$MESHES_N"
}

# Node loss: a worker killed (SIGKILL) mid-shard, twice; the coordinator restarted (docker
# restart, SIGTERM) and killed (SIGKILL, then started) mid-run with its state on a volume.
case_node_loss() {
  # Two kills and two coordinator restarts, each needing a live lease: 576 meshes in shards of 3
  # keep three workers busy for about 30 s at today's labelling speed (96 were done in 8 s, before
  # the restarts, once labelling got 2.5 times faster).
  prepare $((MESHES_N * 24))
  net_up
  local lease=4
  run_coordinator --shard-size=3 --lease-secs=$lease
  local w=("$P-w1" "$P-w2" "$P-w3") i victim shard t0 t1 k how done_before
  for i in 1 2 3; do run_worker "w$i"; done
  for k in 1 2; do
    while :; do
      wait_until "a worker mid-shard" 60 busy_worker "${w[@]}" || fail "no worker mid-shard"
      read -r victim shard < <(busy_worker "${w[@]}")
      t0=$(now)
      docker kill -s KILL "$victim" >/dev/null
      # What it held when it died: a shard takes well under a second here, so the one seen
      # busy may have been committed (and the next not yet leased) by the time of the kill.
      shard=$(current_shard "$victim")
      [ -n "$shard" ] && break
      say "$victim was between shards when killed; once more"
      docker start "$victim" >/dev/null
    done
    say "killed $victim mid-shard $shard"
    # Recovered: the shard is leased again (to another worker, once its lease ran out).
    wait_until "shard $shard leased again" 60 leased_again "$t0" "$shard" ||
      fail "shard $shard was not leased again"
    t1=$(log_time_after "$t0" "leased .*shard=$shard ")
    echo "figure: killed-worker-recovery-$k = $(elapsed "$t0" "$t1") s (docker kill -s KILL mid-shard; --lease-secs=$lease; until the shard is leased again)"
    docker start "$victim" >/dev/null
  done
  for how in restart kill; do
    wait_until "a live lease before the $how" 60 st 'd["shards"]["leased"] > 0' ||
      fail "no lease before the $how"
    done_before=$(status | js 'd["shards"]["done"]')
    t0=$(now)
    if [ "$how" = restart ]; then
      docker restart -t 10 "$COORD" >/dev/null
    else
      docker kill -s KILL "$COORD" >/dev/null
      docker start "$COORD" >/dev/null
    fi
    wait_until "the coordinator back" 60 docker exec "$COORD" uop farm health \
      http://127.0.0.1:8081 --service uop.farm.v1.Farm || fail "the coordinator did not come back"
    t1=$(now)
    wait_until "a commit after the $how" 90 st "d['shards']['done'] > $done_before or d['finished']" ||
      fail "no commit after the coordinator's $how"
    echo "figure: coordinator-$how-serving = $(elapsed "$t0" "$t1") s, next-commit = $(elapsed "$t0" "$(now)") s (docker $how; state on a volume)"
  done
  [ "$(logs "$COORD" | grep -c 'resumed job from')" -ge 2 ] || fail "the coordinator did not resume twice"
  finish_and_verify
}

# Partition: a worker holding a lease cut off (docker network disconnect) for longer than the
# lease, then reconnected. Its publish never lands; another worker redoes the shard exactly once.
victim_noticed() { logs "$1" | grep -Eq 'lease deadline passed|lease lost|lapsed|completion refused'; }

case_partition_worker() {
  # Shards of 16 objects take about as long as the 4 s lease (0.15–0.6 s an object here): the
  # cut-off worker either is still labelling when its lease lapses or finishes and is refused
  # the completion once it is reconnected, which the check below waits for.
  prepare $((MESHES_N * 8 / 3))
  net_up
  local lease=4
  run_coordinator --shard-size=16 --lease-secs=$lease --no-speculate
  local w=("$P-w1" "$P-w2" "$P-w3") i victim shard id t0 commits redo state
  for i in 1 2 3; do run_worker "w$i"; done
  while :; do
    wait_until "a worker mid-shard" 60 busy_worker "${w[@]}" || fail "no worker mid-shard"
    read -r victim shard < <(busy_worker "${w[@]}")
    id=$(worker_id "$victim")
    t0=$(now)
    docker network disconnect "$NET" "$victim"
    # Still holding it once cut off (it may have committed it just before).
    shard=$(current_shard "$victim")
    [ -n "$shard" ] && break
    say "$victim was between shards when cut off; once more"
    docker network connect "$NET" "$victim"
  done
  say "cut $victim ($id) off holding shard $shard for $((lease * 5 / 2)) s"
  sleep $((lease * 5 / 2))
  docker network connect "$NET" "$victim"
  finish_and_verify
  commits=$(logs "$COORD" | grep "shard committed" | grep -c "shard=$shard " || true)
  expect_eq "$commits" 1 "commits of shard $shard"
  if logs "$COORD" | grep "shard committed" | grep "shard=$shard " | grep "worker=$id " >/dev/null; then
    fail "the cut-off worker's publish of shard $shard landed"
  fi
  redo=$(logs -t "$COORD" | python3 -c '
import sys, datetime
t, shard, me = float(sys.argv[1]), sys.argv[2], sys.argv[3]
n = 0
for line in sys.stdin:
    stamp, _, rest = line.partition(" ")
    d = datetime.datetime.fromisoformat(stamp[:26].rstrip("Z") + "+00:00").timestamp()
    if d > t and " leased " in rest and f"shard={shard} " in rest and f"worker={me} " not in rest:
        n += 1
print(n)' "$t0" "$shard" "$id")
  expect_eq "$redo" 1 "leases of shard $shard to other workers after the cut"
  # The cut-off worker noticed and dropped the shard (or, had it finished labelling before its
  # lease lapsed, was refused the completion), then carried on or finished.
  # Waited for, not looked up once: a completion retried across the cut can land after the run
  # finished.
  wait_until "$victim to notice" 60 victim_noticed "$victim" ||
    fail "$victim did not notice: $(logs "$victim" | tail -n 5)"
  state=$(docker inspect -f '{{.State.Status}} {{.State.ExitCode}}' "$victim")
  [ "$state" = "exited 0" ] || [ "$state" = "running 0" ] || fail "$victim: $state"
  say "cut-off worker: $(logs "$victim" | grep -E 'lease deadline passed|lease lost|lapsed|completion refused' | head -n 3 | cut -c1-200 | tr '\n' ' ')"
}

# Partition: the coordinator cut off from every worker for two lease times. With one attempt
# allowed per shard, a single counted attempt would quarantine a shard.
case_partition_coordinator() {
  prepare
  net_up
  local lease=3 i
  run_coordinator --shard-size=4 --lease-secs=$lease --max-attempts=1 --no-speculate
  for i in 1 2 3; do run_worker "w$i"; done
  wait_until "three leases" 60 st 'd["shards"]["leased"] == 3' || fail "never three leases"
  docker network disconnect "$NET" "$COORD"
  say "coordinator cut off for $((lease * 2 + 1)) s"
  sleep $((lease * 2 + 1))
  docker network connect --alias coordinator "$NET" "$COORD"
  finish_and_verify
}

# Rolling restart: docker stop (SIGTERM) each worker in turn, then start it again: each lease
# is released within seconds (measured: SIGTERM to the coordinator's "lease released"), and no
# attempt is counted (one allowed per shard; the 60 s lease would not lapse by itself).
case_rolling_restart() {
  # Enough shards that the run outlasts all three stops and restarts: with 72 meshes (18
  # shards of well under a second each) it once finished before the third worker was stopped.
  prepare $((MESHES_N * 16))
  net_up
  run_coordinator --shard-size=4 --lease-secs=60 --max-attempts=1 --no-speculate
  local i c shard id t0 t1 secs worst=0
  for i in 1 2 3; do run_worker "w$i"; done
  for i in 1 2 3; do
    c="$P-w$i"
    wait_until "$c mid-shard" 90 busy_worker "$c" || fail "$c never mid-shard"
    read -r c shard < <(busy_worker "$c")
    id=$(worker_id "$c")
    t0=$(now)
    docker stop -t 60 "$c" >/dev/null
    # The shard held at SIGTERM, which is not always the one seen busy: a shard takes well under
    # a second here, and the worker may have committed it and leased the next meanwhile. The
    # worker finishes the object in progress first, so when that was the shard's last object
    # it commits the shard instead of releasing it: either way the lease ends at once, with no
    # attempt counted.
    local after how
    after=$(logs "$c" | awk '/shutdown requested/ { buf = "" } { buf = buf $0 "\n" } END { printf "%s", buf }')
    how=$(grep -Eo '(released on shutdown|committed) shard=[0-9]+' <<<"$after" | head -n 1 || true)
    [ -n "$how" ] || fail "$c: neither 'released on shutdown' nor 'committed' after SIGTERM"
    shard=$(grep -Eo '[0-9]+$' <<<"$how")
    if [[ $how == released* ]]; then
      t1=$(log_time_after "$t0" "lease released worker=$id shard=$shard( |\$)")
    else
      t1=$(log_time_after "$t0" "shard committed worker=$id shard=$shard( |\$)")
    fi
    [ -n "$t1" ] || fail "$c: the coordinator saw no end of the lease on shard $shard after SIGTERM"
    secs=$(elapsed "$t0" "$t1")
    echo "figure: sigterm-lease-release-w$i = $secs s (docker stop, shard $shard ${how% shard=*})"
    python3 -c "import sys; sys.exit(0 if $secs < 10 else 1)" || fail "$c released in $secs s"
    expect_eq "$(docker inspect -f '{{.State.ExitCode}}' "$c")" 0 "$c exit code after SIGTERM"
    worst=$(python3 -c "print(max($worst, $secs))")
    docker start "$c" >/dev/null
  done
  echo "figure: sigterm-lease-release-max = $worst s"
  finish_and_verify
}

# A worker whose output volume is not the coordinator's: it publishes into its own /data/out,
# the coordinator finds nothing there. No shard is quarantined or charged (one attempt allowed),
# the worker is named in the status and stops saying why; the healthy workers finish.
case_unshared_output() {
  prepare
  net_up
  docker volume create --label "uop-test=$P" "$P-other" >/dev/null
  run_coordinator --shard-size=4 --lease-secs=10 --max-attempts=1 --no-speculate
  run_worker stray "$P-other"
  wait_until "the stray worker to stop" 120 container_stopped "$P-stray" ||
    fail "the stray worker did not stop"
  local log code
  log=$(logs "$P-stray")
  code=$(docker inspect -f '{{.State.ExitCode}}' "$P-stray")
  [ "$code" -ne 0 ] || fail "the stray worker exited 0"
  grep -q "this worker's output is not the coordinator's" <<<"$log" ||
    fail "the stray worker does not say why: $(tail -n 3 <<<"$log")"
  grep -q '/data/out' <<<"$log" || fail "the stray worker does not name the output"
  st 'any(w["name"] == "stray" and "not in the coordinator" in w["last_fault"] for w in d["workers"])' ||
    fail "the status does not name the stray worker: $(status)"
  st 'd["shards"]["quarantined"] == 0 and d["shards"]["leased"] == 0' ||
    fail "a shard was charged: $(status)"
  # `grep` reads it all (not `-q`): quitting at the first match let the status's later lines
  # meet a closed pipe, and under pipefail that failed the case now and then.
  docker exec "$COORD" uop farm status http://127.0.0.1:50051 | grep stray >/dev/null ||
    fail "uop farm status does not list the stray worker"
  say "stray worker said: $(grep -m1 "output is not the coordinator's" <<<"$log" | cut -c1-400)"
  run_worker w1
  run_worker w2
  finish_and_verify
}

# ---------------------------------------------------------------------------------------------
# Entry points.

run_case() {
  local name=$1
  P="${P:-uopt-${name}-$$}"
  WORK=$(mktemp -d "/tmp/uop-containers-$name.XXXXXX")
  chmod 0755 "$WORK"
  export P WORK
  trap cleanup EXIT
  trap 'exit 143' TERM INT
  "case_${name//-/_}"
}

if [ "${1:-}" = --case ]; then
  run_case "$2"
  exit 0
fi

command -v docker >/dev/null || skip_or_fail "no docker client"
docker info >/dev/null 2>&1 || skip_or_fail "no docker daemon answers"
docker image inspect "$IMAGE" >/dev/null 2>&1 || skip_or_fail "no image $IMAGE"
UOP="${UOP_BINARY:-}"
if [ -z "$UOP" ]; then
  UOP="${CARGO_TARGET_DIR:-$ROOT/target}/debug/uop"
  [ -x "$UOP" ] || UOP=$(command -v uop || true)
fi
if [ -z "$UOP" ] || [ ! -x "$UOP" ]; then skip_or_fail "no host uop binary (set UOP_BINARY)"; fi
UOP=$(realpath "$UOP")
export UOP MESHES_N="${UOP_MESH_COUNT:-24}"
command -v timeout >/dev/null || skip_or_fail "no timeout(1)"

cases=("$@")
[ "${#cases[@]}" -gt 0 ] || cases=("${ALL_CASES[@]}")
passed=0
failed=0
failures=()
total_start=$SECONDS
for c in "${cases[@]}"; do
  start=$SECONDS
  say "=== $c"
  rc=0
  P="uopt-$c-$$"
  P="$P" timeout -k 15 "$CASE_TIMEOUT" "$SELF" --case "$c" || rc=$?
  # Whatever the case left (a SIGKILL after the timeout skips its traps).
  remove_all "$P"
  secs=$((SECONDS - start))
  if [ "$rc" -eq 0 ]; then
    passed=$((passed + 1))
    say "--- $c passed in $secs s"
  else
    failed=$((failed + 1))
    failures+=("$c")
    [ "$rc" -eq 124 ] && say "--- $c timed out after $CASE_TIMEOUT s"
    say "--- $c FAILED (exit $rc) in $secs s"
  fi
  echo "figure: case-$c = $secs s"
done
leftover=$(docker ps -aq --filter "label=uop-test"; docker ps -aq --filter "name=uopt-"
  docker volume ls -q --filter "label=uop-test"; docker network ls -q --filter "label=uop-test")
if [ -n "$leftover" ]; then
  say "containers left behind: $leftover"
  failed=$((failed + 1))
fi
say "all cases in $((SECONDS - total_start)) s${failures[*]:+; failed: ${failures[*]}}"
echo "containers: $passed passed, $failed failed"
[ "$failed" -eq 0 ]
