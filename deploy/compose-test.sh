#!/usr/bin/env bash
# `make compose-test`: build the image, run the compose swarm, crash-restart one node and
# partition two, check that the chains catch up and reconverge, tear everything down.
#
# Uses `docker compose` or `docker-compose`, whichever is present. The base image is
# $BFTSLAM_BASE_IMAGE when set, else python:3.11-slim when the engine has it, else a local one
# built from Debian packages by deploy/base-image.sh (kept: later runs reuse it). Wheels are
# prepared on the host (deploy/wheels.sh), so the build needs no network inside containers.
set -euo pipefail
cd "$(dirname "$0")/.."

python=${PYTHON_BIN:-.venv/bin/python}
say() { echo "compose-test: $*" >&2; }

if docker compose version >/dev/null 2>&1; then
    compose=(docker compose)
elif command -v docker-compose >/dev/null 2>&1; then
    compose=(docker-compose)
else
    say "error: neither \`docker compose\` nor docker-compose is installed"
    exit 2
fi
docker info >/dev/null 2>&1 || { say "error: no Docker Engine answers (docker info)"; exit 2; }

# Never pull: machines without a registry would hang or fail on it.
if [[ -z "${BFTSLAM_BASE_IMAGE:-}" ]]; then
    if docker image inspect python:3.11-slim >/dev/null 2>&1; then
        BFTSLAM_BASE_IMAGE=python:3.11-slim
    else
        BFTSLAM_BASE_IMAGE=$(deploy/base-image.sh)
    fi
fi
export BFTSLAM_BASE_IMAGE

start=$SECONDS
deploy/wheels.sh "$python"
# The project name keeps this run apart from a user's own `docker compose up` of the same file.
project=bftslamtest$$
say "building bftslam:latest on $BFTSLAM_BASE_IMAGE"
# One service builds the image; every other service runs the same tag.
COMPOSE_PROJECT_NAME=$project "${compose[@]}" build -q router
say "image built in $((SECONDS - start)) s"
# Superseded images of earlier builds (untagged runtime and app stages) would pile up on a CI
# machine; the dependency stage stays as the cache of the next build.
docker image prune -f --filter label=org.bftslam.stage=runtime >/dev/null
docker image prune -f --filter label=org.bftslam.stage=app >/dev/null

exec "$python" deploy/compose_test.py --project "$project" -- "${compose[@]}"
