#!/usr/bin/env bash
# Build the image and run the compose stack end to end, on a machine with no registry.
#
#   docker/check.sh            (as root, or a user with sudo; .ci/run calls it)
#
# 1. Installs Debian's docker.io, debootstrap and docker-compose (Compose v1) when missing.
# 2. Uses the Docker engine that answers (DOCKER_HOST or the default socket); else starts
#    a dockerd of its own (data root DTTGF_DOCKER_ROOT, socket under /run/dttgf-docker),
#    overlay2 first, vfs when overlay2 cannot start, and stops it on exit.
# 3. Makes the base images with debootstrap (Debian bookworm's python3 and redis-server),
#    imported with `docker import`; skipped when the tag exists (the data root keeps them).
# 4. Builds the CPU image with the legacy builder and --network host: pip reaches the index
#    with the host's CA bundle (put in the base image), torch comes from the host's
#    find-links directory, served on loopback for the build.
# 5. Runs docker/e2e.py with the host's Python: the stack up, the end-to-end job and the
#    faults (worker killed, Redis restarted, two workers). Everything is torn down on exit,
#    volumes included.
#
# Fails loudly (non-zero) when any step cannot run: a machine without a working Docker
# engine fails this check, it never skips it.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD

log() { echo "docker-check: $*" >&2; }
die() { log "FAIL: $*"; exit 1; }

SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO=sudo

PY_IMAGE=${DTTGF_LOCAL_PYTHON_IMAGE:-dttgf-local/python:3.11-bookworm}
REDIS_IMAGE=${DTTGF_LOCAL_REDIS_IMAGE:-dttgf-local/redis:7.0-bookworm}
IMAGE=dttgf:cpu
MIRROR=${DTTGF_DEBIAN_MIRROR:-http://deb.debian.org/debian}
DOCKER_ROOT=${DTTGF_DOCKER_ROOT:-/var/lib/dttgf-docker}
RUN_DIR=/run/dttgf-docker
PROJECT=${DTTGF_CHECK_PROJECT:-dttgf-check}
WORK=$(mktemp -d /tmp/dttgf-docker-check.XXXXXX)
T0=$(date +%s)

STARTED_DOCKERD=""
WHEEL_SERVER=""
COMPOSE_UP=""

cleanup() {
  local rc=$?
  set +e
  if [ -n "$COMPOSE_UP" ]; then
    log "tearing the stack down (volumes included)"
    "${COMPOSE[@]}" down -v --remove-orphans --timeout 10 >&2
  fi
  [ -n "$WHEEL_SERVER" ] && kill "$WHEEL_SERVER" 2>/dev/null
  if [ -n "$STARTED_DOCKERD" ]; then
    log "stopping the dockerd this script started (its data root keeps the images)"
    $SUDO kill "$STARTED_DOCKERD" 2>/dev/null
    for _ in $(seq 100); do $SUDO kill -0 "$STARTED_DOCKERD" 2>/dev/null || break; sleep 0.2; done
    # What it leaves mounted (its data root bound on itself, the default netns under its
    # exec root); deepest first.
    findmnt -rn -o TARGET | grep -E "^($DOCKER_ROOT|$RUN_DIR)(/|$)" | sort -r \
      | while read -r m; do $SUDO umount "$m"; done
  fi
  rm -rf "$WORK"
  log "exit $rc after $(( $(date +%s) - T0 )) s"
  exit "$rc"
}
trap cleanup EXIT
# A signal ends the script through the EXIT trap too (the stack is torn down).
trap 'exit 130' INT
trap 'exit 143' TERM

# --- 1. tools ---------------------------------------------------------------------------
missing=()
command -v dockerd >/dev/null || missing+=(docker.io)
command -v docker >/dev/null || missing+=(docker.io)
command -v debootstrap >/dev/null || missing+=(debootstrap)
if ! docker compose version >/dev/null 2>&1 && ! command -v docker-compose >/dev/null; then
  missing+=(docker-compose)
fi
if [ ${#missing[@]} -gt 0 ]; then
  log "installing ${missing[*]} with apt"
  apt_install() { $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends "$@"; }
  apt_install "${missing[@]}" >&2 || { $SUDO apt-get update >&2 && apt_install "${missing[@]}" >&2; } \
    || die "could not install ${missing[*]}"
fi
# Compose v2 when the docker CLI has it, else Debian's docker-compose 1.29 (v1).
if docker compose version >/dev/null 2>&1; then
  COMPOSE_BIN=(docker compose)
else
  COMPOSE_BIN=(docker-compose)
fi

# --- 2. the Docker engine ---------------------------------------------------------------
if ! docker info >/dev/null 2>&1; then
  export DOCKER_HOST=unix://$RUN_DIR/docker.sock
  if ! docker info >/dev/null 2>&1; then
    $SUDO mkdir -p "$DOCKER_ROOT" "$RUN_DIR"
    start_dockerd() {  # $@: extra dockerd flags
      log "starting dockerd (data root $DOCKER_ROOT, socket $DOCKER_HOST) $*"
      # No iptables rules and no docker0: containers reach each other on compose's own
      # bridge, published ports go through docker-proxy on the host's loopback, and the
      # host's firewall (shared with other users) is left as it is. Builds use the host
      # network, so nothing needs NAT.
      $SUDO setsid dockerd --data-root "$DOCKER_ROOT" --exec-root "$RUN_DIR/exec" \
        --pidfile "$RUN_DIR/dockerd.pid" -H "$DOCKER_HOST" \
        --iptables=false --ip6tables=false --bridge=none "$@" \
        >"$RUN_DIR/dockerd.log" 2>&1 </dev/null &
      STARTED_DOCKERD=$!
      for _ in $(seq 150); do
        docker info >/dev/null 2>&1 && return 0
        $SUDO kill -0 "$STARTED_DOCKERD" 2>/dev/null || break
        sleep 0.2
      done
      tail -20 "$RUN_DIR/dockerd.log" >&2
      $SUDO kill "$STARTED_DOCKERD" 2>/dev/null || true
      wait "$STARTED_DOCKERD" 2>/dev/null || true
      STARTED_DOCKERD=""
      return 1
    }
    start_dockerd || start_dockerd --storage-driver vfs \
      || die "dockerd does not start here (see $RUN_DIR/dockerd.log): no Docker engine, no check"
  fi
fi
log "engine: $(docker version --format '{{.Server.Version}}') storage $(docker info --format '{{.Driver}}'), compose: ${COMPOSE_BIN[*]}"

# --- 3. base images ---------------------------------------------------------------------
# The CA bundle the host's pip trusts (pip config's cert, else the system bundle): inside
# a build it is the only way to the package index through this network.
host_ca() {
  local ca=${PIP_CERT:-}
  [ -n "$ca" ] || ca=$(python3 -m pip config list 2>/dev/null | sed -n "s/^global\.cert='\(.*\)'$/\1/p" | head -1)
  [ -n "$ca" ] || ca=/etc/ssl/certs/ca-certificates.crt
  [ -f "$ca" ] || die "no CA bundle at $ca"
  echo "$ca"
}

debootstrap_image() {  # tag include-list setup-function docker-import-changes...
  local tag=$1 include=$2 setup=$3; shift 3
  if docker image inspect "$tag" >/dev/null 2>&1; then
    log "base image $tag exists (cached)"
    return
  fi
  local t=$SECONDS rootfs="$WORK/rootfs-${tag//[\/:]/-}"
  log "debootstrap --variant=minbase bookworm with $include -> $tag"
  $SUDO debootstrap --variant=minbase --include="$include" bookworm "$rootfs" "$MIRROR" \
    >"$WORK/debootstrap.log" 2>&1 || { tail -30 "$WORK/debootstrap.log" >&2; die "debootstrap for $tag"; }
  "$setup" "$rootfs"
  # What a container never needs: the package cache and lists, docs, man pages, locales.
  $SUDO rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/* \
    "$rootfs"/usr/share/doc "$rootfs"/usr/share/man "$rootfs"/usr/share/locale
  local changes=()
  for c in "$@"; do changes+=(--change "$c"); done
  $SUDO tar -C "$rootfs" --numeric-owner -c . | docker import "${changes[@]}" - "$tag" >/dev/null
  $SUDO rm -rf "$rootfs"
  log "base image $tag made in $(( SECONDS - t )) s"
}

setup_python() {
  local ca
  ca=$(host_ca)
  $SUDO install -m 0644 "$ca" "$1/usr/local/share/host-ca-bundle.crt"
}
setup_redis() {
  # /data owned by the redis user: a new named volume takes the image's owner and mode.
  $SUDO mkdir -p "$1/data"
  $SUDO chroot "$1" chown redis:redis /data
}

debootstrap_image "$PY_IMAGE" python3,python3-venv,ca-certificates setup_python \
  'ENV PIP_CERT=/usr/local/share/host-ca-bundle.crt' \
  'ENV LANG=C.UTF-8' 'CMD ["python3"]'
debootstrap_image "$REDIS_IMAGE" redis-server setup_redis \
  'USER redis' 'WORKDIR /data' 'VOLUME /data' 'EXPOSE 6379' 'CMD ["redis-server"]'

# --- 4. the image -----------------------------------------------------------------------
# The CPU torch wheel lies in the directory the host's pip finds links in; the build reaches
# it over loopback (--network host), so it is never copied into the build context.
WHEELS=${DTTGF_TORCH_WHEELS:-$(python3 -m pip config list 2>/dev/null | sed -n "s/^global\.find-links='\(.*\)'$/\1/p" | head -1)}
[ -n "$WHEELS" ] && [ -d "$WHEELS" ] || die "no local wheel directory (pip config find-links; set DTTGF_TORCH_WHEELS)"
# A fixed port: the legacy builder keys every RUN's cache on the build arguments, so a port
# drawn per run would rebuild every layer each time. Another one only when it is taken.
WHEEL_PORT=${DTTGF_WHEEL_PORT:-38219}
if ! python3 -c 'import socket, sys; s = socket.socket(); s.bind(("127.0.0.1", int(sys.argv[1])))' "$WHEEL_PORT" 2>/dev/null; then
  WHEEL_PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  log "port ${DTTGF_WHEEL_PORT:-38219} is taken: torch from port $WHEEL_PORT (no cached layers this time)"
fi
python3 -m http.server --bind 127.0.0.1 --directory "$WHEELS" "$WHEEL_PORT" >"$WORK/wheels.log" 2>&1 &
WHEEL_SERVER=$!
BUILD_ARGS=(--build-arg "BASE_IMAGE=$PY_IMAGE" --build-arg TORCH_VARIANT=cpu
            --build-arg "TORCH_INDEX_URL=${DTTGF_PIP_INDEX_URL:-https://pypi.org/simple}"
            --build-arg "TORCH_FIND_LINKS=http://127.0.0.1:$WHEEL_PORT/")
t=$SECONDS
log "building $IMAGE (legacy builder, host network)"
# The build stage gets a tag of its own: untagged, its layers (torch, the dependencies, the
# compiled kernels) would be pruned below as dangling and never reused.
for target in build runtime; do
  tag=$IMAGE; [ "$target" = runtime ] || tag=$IMAGE-$target
  DOCKER_BUILDKIT=0 docker build --network host -f docker/Dockerfile "${BUILD_ARGS[@]}" \
    --target "$target" -t "$tag" . >&2 || die "docker build --target $target"
done
BUILD_S=$(( SECONDS - t ))
kill "$WHEEL_SERVER" 2>/dev/null || true
WHEEL_SERVER=""
# Layers of earlier builds that no tag names any more (the disk is shared).
docker image prune -f >/dev/null
log "built $IMAGE in $BUILD_S s, $(docker image inspect "$IMAGE" --format '{{.Size}}') bytes"

# --- 5. the stack, end to end -----------------------------------------------------------
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
ENV_FILE=$WORK/stack.env
{
  echo "DTTGF_TORCH_VARIANT=cpu"
  echo "DTTGF_WORKERS_PER_HOST=2"
  echo "DTTGF_REDIS_PASSWORD=$(python3 -c 'import secrets; print(secrets.token_hex(24))')"
  echo "DTTGF_REDIS_IMAGE=$REDIS_IMAGE"
  echo "DTTGF_BASE_IMAGE=$PY_IMAGE"
  # Free loopback ports: other services of this machine may hold 8000 and 50051.
  echo "DTTGF_API_PUBLISH=$(free_port)"
  echo "DTTGF_GRPC_PUBLISH=$(free_port)"
  echo "DTTGF_WORKER_CPUS=2.0"
} >"$ENV_FILE"
COMPOSE=("${COMPOSE_BIN[@]}" --project-name "$PROJECT" --env-file "$ENV_FILE" -f docker-compose.yml)
# The GPU override must stay valid compose beside the base file (it is not run here).
"${COMPOSE_BIN[@]}" --env-file "$ENV_FILE" -f docker-compose.yml -f docker/compose.gpu.yml config -q \
  || die "docker/compose.gpu.yml does not merge with docker-compose.yml"
COMPOSE_UP=1
PY=${DTTGF_CHECK_PYTHON:-python3}
log "end-to-end test with $PY"
PYTHONPATH=$ROOT "$PY" docker/e2e.py --env-file "$ENV_FILE" --project "$PROJECT" \
  --compose "${COMPOSE_BIN[*]}" --build-seconds "$BUILD_S" || die "end-to-end test"
log "PASS"
