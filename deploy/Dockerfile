# One image for every bftslam service (router, genesis, node, simulator, recorder, dashboard).
#
#   docker build -f deploy/Dockerfile -t bftslam .                  # base python:3.11-slim
#   docker build -f deploy/Dockerfile --build-arg BASE_IMAGE=bftslam-base:bookworm -t bftslam .
#
# BASE_IMAGE: any Debian-like image with Python 3.11 and its venv module; the second form uses
# the local base that deploy/base-image.sh builds from Debian packages (no registry needed).
# Dependencies: when $WHEELS holds wheels (deploy/wheels.sh), they are installed offline
# and the build needs no network; otherwise pip fetches them from PyPI.
ARG BASE_IMAGE=python:3.11-slim
# WHEELS: the wheel folder in the build context (deploy/compose-up.sh; make compose-test uses
# its own). BUILD_ID labels every image of one build (org.bftslam.build), so that whoever
# built it can remove exactly those images, dangling stages included.
ARG WHEELS=deploy/wheels
ARG BUILD_ID=

# Layers are cheap to copy but slow to commit on top of the large environment on some storage
# drivers (fuse-overlayfs diffs the whole tree): so nothing RUNs after it is in place.

# -- deps: a virtual environment with the dependencies only; cached until pyproject.toml or
#    the wheels change.
FROM ${BASE_IMAGE} AS deps
ARG WHEELS
ARG BUILD_ID
LABEL org.bftslam.stage=deps org.bftslam.build=${BUILD_ID}
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
COPY ${WHEELS}/ /wheels/
COPY pyproject.toml /src/pyproject.toml
RUN set -eu; \
    python3 -m venv /opt/bftslam; \
    python3 -c 'import tomllib; p = tomllib.load(open("/src/pyproject.toml", "rb")); \
print("\n".join(p["project"]["dependencies"]))' >/tmp/requirements.txt; \
    if ls /wheels/*.whl >/dev/null 2>&1; then offline="--no-index --find-links /wheels"; \
    else offline=""; fi; \
    /opt/bftslam/bin/pip install -q $offline -r /tmp/requirements.txt

# -- app: bftslam itself, built in a small environment at the same path (so the console
#    script's interpreter line is right) and installed into /out.
FROM ${BASE_IMAGE} AS app
ARG WHEELS
ARG BUILD_ID
LABEL org.bftslam.stage=app org.bftslam.build=${BUILD_ID}
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
COPY ${WHEELS}/ /wheels/
COPY pyproject.toml README.md LICENSE /src/
RUN set -eu; \
    python3 -m venv /opt/bftslam; \
    python3 -c 'import tomllib; p = tomllib.load(open("/src/pyproject.toml", "rb")); \
print("\n".join(p["build-system"]["requires"]))' >/tmp/build-requirements.txt; \
    if ls /wheels/*.whl >/dev/null 2>&1; then offline="--no-index --find-links /wheels"; \
    else offline=""; fi; \
    /opt/bftslam/bin/pip install -q $offline -r /tmp/build-requirements.txt
COPY contracts /src/contracts
COPY node /src/node
COPY runfiles /src/runfiles
COPY simulator /src/simulator
COPY dashboard /src/dashboard
COPY bftslam /src/bftslam
RUN /opt/bftslam/bin/pip install -q --no-deps --no-build-isolation --no-index \
        --target /out/lib/python3.11/site-packages /src \
    && mv /out/lib/python3.11/site-packages/bin /out/bin

# -- runtime: the base, settings and deploy files (rarely changed), the environment, then
#    bftslam (a source change only redoes the last copy).
FROM ${BASE_IMAGE}
ARG BUILD_ID
LABEL org.bftslam.stage=runtime org.bftslam.build=${BUILD_ID}
ENV PATH=/opt/bftslam/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 \
    MPLBACKEND=Agg MPLCONFIGDIR=/tmp/matplotlib
# An unprivileged user; the volume mount points belong to it so that named volumes do too.
RUN groupadd --system --gid 10001 bftslam \
    && useradd --system --uid 10001 --gid bftslam --home-dir /nonexistent --shell /usr/sbin/nologin bftslam \
    && mkdir -p /data /shared /records \
    && chown bftslam:bftslam /data /shared /records
USER bftslam
WORKDIR /tmp
EXPOSE 7447 8000
ENTRYPOINT ["bftslam-entrypoint"]
CMD ["help"]
COPY deploy/zenoh /etc/bftslam/zenoh
COPY deploy/scenarios /etc/bftslam/scenarios
COPY deploy/entrypoint.sh /usr/local/bin/bftslam-entrypoint
COPY deploy/swarm_watch.py /usr/local/lib/bftslam/swarm_watch.py
COPY --from=deps /opt/bftslam /opt/bftslam
COPY --from=app /out/ /opt/bftslam/
