#!/usr/bin/env bash
# `make compose-test`: the documented path (`make compose-up`, i.e. deploy/compose-up.sh) from
# nothing, then the swarm's checks, then everything this run created is removed.
#
# Every name is this run's own (id bftslamtest<pid>): the compose project, the image tag, the
# base image tag, the wheel folder and the build label org.bftslam.build=<id>, so the run
# starts as a fresh machine does (no base image, image or wheels of an earlier run or of anyone
# else on the engine) and removes exactly what it made: its containers, volumes and network
# (`down -v`), its images (dangling build stages included, found by the label), its base image
# and wheels, and python:3.11-slim only if this run pulled it. Nothing is pruned.
# Uses `docker compose` or `docker-compose`, whichever is present.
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

id=bftslamtest$$
codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-local}")
export COMPOSE_PROJECT_NAME=$id
export BFTSLAM_IMAGE=$id:latest
export BFTSLAM_BASE_TAG=$id-base:$codename
export BFTSLAM_WHEELS_DIR=deploy/.wheels-$id
export BFTSLAM_BUILD_ID=$id
export BFTSLAM_ENV_FILE=none
export BFTSLAM_BUILD_QUIET=1
export PYTHON_BIN=$python
had_slim=0
if docker image inspect python:3.11-slim >/dev/null 2>&1; then had_slim=1; fi

cleanup() {
    local code=$?
    # Any base name interpolates the file for `down`; then whatever a failed `down` left.
    BFTSLAM_BASE_IMAGE=${BFTSLAM_BASE_IMAGE:-$BFTSLAM_BASE_TAG} \
        "${compose[@]}" down -v --remove-orphans >/dev/null 2>&1 || true
    local project=label=com.docker.compose.project=$id
    docker ps -aq --filter "$project" | xargs -r docker rm -f >/dev/null 2>&1 || true
    docker volume ls -q --filter "$project" | xargs -r docker volume rm >/dev/null 2>&1 || true
    docker network ls -q --filter "$project" | xargs -r docker network rm >/dev/null 2>&1 || true
    docker image rm "$BFTSLAM_IMAGE" >/dev/null 2>&1 || true
    # The build stages are dangling images with this run's label (their parents go with them).
    local stages
    stages=$(docker images -aq --filter "label=org.bftslam.build=$id" | sort -u)
    if [[ -n "$stages" ]]; then
        # shellcheck disable=SC2086
        docker image rm $stages >/dev/null 2>&1 || true
    fi
    docker image rm "$BFTSLAM_BASE_TAG" >/dev/null 2>&1 || true
    if ((!had_slim)); then docker image rm python:3.11-slim >/dev/null 2>&1 || true; fi
    rm -rf "$BFTSLAM_WHEELS_DIR"
    local left
    left=$(
        docker images -aq --filter "label=org.bftslam.build=$id"
        docker images -q "$BFTSLAM_IMAGE"
        docker images -q "$BFTSLAM_BASE_TAG"
        docker ps -aq --filter "$project"
        docker volume ls -q --filter "$project"
    )
    if [[ -n "$left" ]]; then
        say "error: images, containers or volumes of this run are left: $(echo $left)"
        code=1
    else
        say "removed every image, container, volume, network and wheel this run created"
    fi
    exit "$code"
}
trap cleanup EXIT

"$python" deploy/compose_test.py --project "$id" -- "${compose[@]}"
