#!/usr/bin/env bash
# make docker-check: build the console's image and run a task step through a container.
#
#   1. the base: $BASE_IMAGE if set; else debian:bookworm-slim if the engine has it or can pull
#      it; else one built here with debootstrap from Debian's packages and `docker import`ed
#      (manway-base:bookworm, kept for the next run), trusting this host's extra CA
#      certificates (/usr/local/share/ca-certificates), so pip works behind a TLS-inspecting
#      proxy.
#   2. the CPU torch wheel that pip uses on this host, staged into docker/wheels/ (ignored by git).
#   3. the image (BuildKit), timed; its size.
#   4. a container with a read-only root file system on a remapped host port, the token set:
#      docker/check_container.py checks health, the token, a task step, a camera JPEG, the
#      live link's WebSocket from the remapped port, the user, the read-only /opt/manway, the
#      key file off the log's volume, that `docker logs` never shows the token, a clean stop.
#
# Needs a Docker engine (DOCKER_HOST is honoured), BuildKit (Docker >= 20.10) and, for the
# base, debootstrap and root. Environment: BASE_IMAGE, IMAGE (manway:check), HOST_PORT
# (18473), DEBIAN_MIRROR, REBUILD_BASE=1, BASE_ONLY=1 (stop after the base), KEEP=1 (leave the container and volumes).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
IMAGE=${IMAGE:-manway:check}
HOST_PORT=${HOST_PORT:-18473}
NAME=manway-check-$$
# The client: $DOCKER, else `docker`; where that one lacks buildx (Docker >= 23 needs it for
# BuildKit) and Debian's 20.10 client (BuildKit built in) is there, that one.
if [ -z "${DOCKER:-}" ]; then
    DOCKER=docker
    if ! docker buildx version >/dev/null 2>&1 && [ -x /usr/bin/docker ] && [ "$(command -v docker)" != /usr/bin/docker ]; then
        DOCKER=/usr/bin/docker
    fi
fi
PYTHON=${PYTHON:-$( [ -x .venv/bin/python ] && echo .venv/bin/python || echo python3 )}
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
log() { printf '\n== %s\n' "$*" >&2; }

$DOCKER info >/dev/null 2>&1 || { echo "no Docker engine answers (start dockerd, or set DOCKER_HOST)" >&2; exit 1; }

# 1. the base ------------------------------------------------------------------------------
build_base() {
    command -v debootstrap >/dev/null || { echo "debootstrap is needed to build a base (apt-get install debootstrap)" >&2; exit 1; }
    local dir
    dir=$(mktemp -d /var/tmp/manway-base.XXXXXX)
    trap 'rm -rf "$dir"' RETURN
    log "building a Debian bookworm base with debootstrap from $MIRROR"
    debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates bookworm "$dir" "$MIRROR" >&2
    cat > "$dir/etc/apt/sources.list" <<EOF
deb $MIRROR bookworm main
deb $MIRROR bookworm-updates main
deb ${MIRROR%/debian}/debian-security bookworm-security main
EOF
    # this host's extra CA certificates (a TLS-inspecting proxy's), and pip told to use the
    # system's bundle rather than its own
    if compgen -G "/usr/local/share/ca-certificates/*.crt" >/dev/null; then
        cp /usr/local/share/ca-certificates/*.crt "$dir/usr/local/share/ca-certificates/"
        chroot "$dir" update-ca-certificates >&2
    fi
    printf '[global]\ncert = /etc/ssl/certs/ca-certificates.crt\n' > "$dir/etc/pip.conf"
    chmod 0755 "$dir"  # mktemp made it 0700: it becomes the image's /
    rm -rf "$dir"/var/cache/apt/archives/*.deb "$dir"/var/lib/apt/lists/* "$dir"/var/log/* "$dir"/tmp/*
    tar -C "$dir" --numeric-owner -c . | $DOCKER import \
        --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
        --change 'ENV LANG=C.UTF-8' --change 'CMD ["/bin/bash"]' - manway-base:bookworm >&2
}

if [ -z "${BASE_IMAGE:-}" ]; then
    if $DOCKER image inspect debian:bookworm-slim >/dev/null 2>&1 \
       || timeout 60 $DOCKER pull -q debian:bookworm-slim >/dev/null 2>&1; then
        BASE_IMAGE=debian:bookworm-slim
    else
        if [ -n "${REBUILD_BASE:-}" ] || ! $DOCKER image inspect manway-base:bookworm >/dev/null 2>&1; then
            SECONDS=0
            build_base
            echo "base built in ${SECONDS} s" >&2
        fi
        BASE_IMAGE=manway-base:bookworm
    fi
fi
log "base: $BASE_IMAGE"
[ -n "${BASE_ONLY:-}" ] && exit 0

# 2. the CPU torch wheel -------------------------------------------------------------------
TORCH=$(grep -E '^torch==' constraints.txt | head -1)
case "$TORCH" in *+cpu) ;; *) echo "constraints.txt pins $TORCH, not a +cpu build" >&2; exit 1 ;; esac
if ! compgen -G "docker/wheels/torch-${TORCH#torch==}-*.whl" >/dev/null; then
    log "staging $TORCH into docker/wheels/"
    rm -f docker/wheels/torch-*.whl
    $PYTHON -m pip download -q --no-deps --only-binary=:all: --python-version 3.11 --platform manylinux_2_28_x86_64 \
        -d docker/wheels "$TORCH" \
        || { echo "pip finds no $TORCH here: put the CPU wheel into docker/wheels/ (docker/README.md)" >&2; exit 1; }
fi
ls -l docker/wheels/torch-*.whl >&2

# 3. the image -----------------------------------------------------------------------------
log "building $IMAGE"
start=$(date +%s)
DOCKER_BUILDKIT=1 $DOCKER build ${DOCKER_BUILD_FLAGS:-} -f docker/Dockerfile --build-arg "BASE_IMAGE=$BASE_IMAGE" \
    -t "$IMAGE" . >&2
build_s=$(( $(date +%s) - start ))
size=$($DOCKER image inspect -f '{{.Size}}' "$IMAGE")
echo "image $IMAGE: $(( size / 1000000 )) MB ($size bytes), built in ${build_s} s on $(nproc) cores" >&2

# 4. a container and a task step through it ------------------------------------------------
TOKEN=$($PYTHON -c 'import secrets; print(secrets.token_urlsafe(24))')
cleanup() {
    [ -n "${KEEP:-}" ] && return
    $DOCKER rm -f "$NAME" >/dev/null 2>&1 || true
    $DOCKER volume rm -f "$NAME-data" "$NAME-keys" >/dev/null 2>&1 || true
}
trap cleanup EXIT
log "starting $NAME on 127.0.0.1:$HOST_PORT"
$DOCKER run -d --name "$NAME" --read-only --tmpfs /tmp:rw,nosuid,nodev,size=256m \
    -p "127.0.0.1:$HOST_PORT:8000" -e MANWAY_TOKEN="$TOKEN" -e MANWAY_REALTIME_FACTOR=0 \
    -v "$NAME-data:/data" -v "$NAME-keys:/keys" "$IMAGE" >/dev/null
MANWAY_TOKEN="$TOKEN" $PYTHON docker/check_container.py --docker "$DOCKER" --container "$NAME" \
    --url "http://127.0.0.1:$HOST_PORT" --image "$IMAGE"
echo "docker-check passed: image $(( size / 1000000 )) MB, built in ${build_s} s" >&2
