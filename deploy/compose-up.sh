#!/usr/bin/env bash
# `make compose-up`: every step from a bare Docker Engine to a running compose swarm.
#
#   deploy/compose-up.sh [--detach] [SERVICE...]      # default service: swarm (attached)
#
# 1. a Python 3.11 base image: $BFTSLAM_BASE_IMAGE when set; else python:3.11-slim when the
#    engine has it or a registry gives it (a pull of at most BFTSLAM_PULL_TIMEOUT s, default 60);
#    else one built from Debian packages by deploy/base-image.sh (tag $BFTSLAM_BASE_TAG,
#    default bftslam-base:<codename>; needs root);
# 2. the dependencies' wheels in $BFTSLAM_WHEELS_DIR (default deploy/wheels; deploy/wheels.sh),
#    so the image build needs no network;
# 3. the image $BFTSLAM_IMAGE (default bftslam:latest), built by compose;
# 4. the base image's name written to .env (BFTSLAM_ENV_FILE=none: not), so that a plain
#    `docker compose up swarm` (or build, down, ...) works from then on;
# 5. `docker compose up swarm` (`up -d` with --detach).
#
# Compose settings (BYZANTINE, SPEED, COMPOSE_PROJECT_NAME, ...) pass through the environment.
# Uses `docker compose` (v2) or `docker-compose` (v1), whichever is installed.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { echo "compose-up: $*" >&2; }
die() { say "error: $*"; exit 2; }

detach=()
if [[ "${1:-}" == --detach ]]; then detach=(-d); shift; fi
services=("$@")
[[ ${#services[@]} -gt 0 ]] || services=(swarm)

if docker compose version >/dev/null 2>&1; then
    compose=(docker compose)
elif command -v docker-compose >/dev/null 2>&1; then
    compose=(docker-compose)
else
    die "neither \`docker compose\` nor docker-compose is installed (see docs/deploy.md)"
fi
docker info >/dev/null 2>&1 || die "no Docker Engine answers (docker info failed)"

python=${PYTHON_BIN:-.venv/bin/python}
[[ -x "$python" ]] || die "$python not found: run \`make install\` (or \`make compose-up\`)"

if [[ -z "${BFTSLAM_BASE_IMAGE:-}" ]]; then
    if docker image inspect python:3.11-slim >/dev/null 2>&1; then
        BFTSLAM_BASE_IMAGE=python:3.11-slim
    elif timeout "${BFTSLAM_PULL_TIMEOUT:-60}" docker pull -q python:3.11-slim >/dev/null 2>&1; then
        say "pulled python:3.11-slim"
        BFTSLAM_BASE_IMAGE=python:3.11-slim
    else
        say "no registry gives python:3.11-slim: building a base image from Debian packages"
        BFTSLAM_BASE_IMAGE=$(deploy/base-image.sh ${BFTSLAM_BASE_TAG:+"$BFTSLAM_BASE_TAG"})
    fi
fi
export BFTSLAM_BASE_IMAGE
say "base image $BFTSLAM_BASE_IMAGE"

deploy/wheels.sh "$python"

start=$SECONDS
say "building ${BFTSLAM_IMAGE:-bftslam:latest} (the first build takes a few minutes)"
# One service builds the image; every other service runs the same tag.
"${compose[@]}" build ${BFTSLAM_BUILD_QUIET:+-q} router
say "image ready in $((SECONDS - start)) s"

env_file=${BFTSLAM_ENV_FILE:-.env}
if [[ "$env_file" != none ]]; then
    # Keep every other line of the user's .env; replace only ours.
    touch "$env_file"
    grep -v '^BFTSLAM_BASE_IMAGE=' "$env_file" >"$env_file.tmp" || true
    echo "BFTSLAM_BASE_IMAGE=$BFTSLAM_BASE_IMAGE" >>"$env_file.tmp"
    mv "$env_file.tmp" "$env_file"
    say "wrote BFTSLAM_BASE_IMAGE=$BFTSLAM_BASE_IMAGE to $env_file: \`${compose[*]} up swarm\` works from now on"
fi

say "starting the swarm: ${compose[*]} up ${detach[*]} ${services[*]}"
exec "${compose[@]}" up "${detach[@]}" "${services[@]}"
