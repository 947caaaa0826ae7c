# A whole bftslam swarm in containers: a Zenoh router, the genesis (one-shot), eight robot
# nodes with their own ledger volumes, the simulator, the recorder and the dashboard.
#
#   make compose-up                      # the first time: base image, wheels, image, then
#                                        # `docker compose up swarm`; open http://localhost:8000/
#   docker compose up swarm              # (or docker-compose up swarm) afterwards
#   BYZANTINE=5 ATTACK=random:9 docker compose up swarm
#   docker compose down -v               # stop and delete every container, network, volume
#
# Settings (environment or an .env file next to this file; defaults in brackets):
#   BYZANTINE [2]          Byzantine robots: the last ids (robots 6 and 7 by default), 0..7
#   ATTACK [constant:9]    their attack: any `bftslam node --attack`, e.g. random:9
#   MODE [secured]         secured | unsecured | gnc: which loop closures enter the maps
#   SPEED [10]             simulated seconds per wall second
#   DURATION [forever]     simulated seconds, or forever (until the swarm is stopped)
#   SEED [1]               seed of the simulator and of the nodes
#   SCENARIO [demo]        shipped name (demo: the thesis with every robot starting in a row at
#                          one scene; thesis) or a file in the image (/etc/bftslam/scenarios/dense.toml)
#   PGO_INTERVAL []        simulated seconds between map optimisations (default 60, gnc 600)
#   PROXIMITY_FILTER [on]  off: every node hears every other (radio range ignored)
#   SIGNER_LIMIT []        PoA signer limit (default floor(N/2)+1)
#   SWARM [swarm]          swarm id
#   ROUTER [tcp/router:7447]  the router's endpoint (another host's for multi-host runs)
#   DASHBOARD_BIND [127.0.0.1]  DASHBOARD_PORT [8000]: where the dashboard is published
#   BFTSLAM_DASHBOARD_TOKEN []  bearer token required on /api when set
#   BFTSLAM_BASE_IMAGE     base image of the build, required: `make compose-up` picks one
#                          (python:3.11-slim, or one built from Debian packages when no
#                          registry answers) and writes it to .env (see docs/deploy.md)
#   BFTSLAM_IMAGE [bftslam:latest]  the image every service runs
# The keys are INSECURE development keys (derivable by anyone): simulations only. The Zenoh
# credentials are fresh per volume (docker compose down -v makes new ones); every service
# mounts the shared volume, so on one Docker host they separate identities, not operators.

# Without BFTSLAM_BASE_IMAGE (environment or .env) compose stops before anything starts and
# says what to run: there is no base image it could pull or build on a machine without a
# registry.
x-image: &image
  image: ${BFTSLAM_IMAGE:-bftslam:latest}
  build:
    context: .
    dockerfile: deploy/Dockerfile
    args:
      BASE_IMAGE: ${BFTSLAM_BASE_IMAGE:?no base image set up on this machine yet. Run `make compose-up` once (base image, wheels, image, then the swarm); `docker compose up swarm` works after it}
      WHEELS: ${BFTSLAM_WHEELS_DIR:-deploy/wheels}
      BUILD_ID: ${BFTSLAM_BUILD_ID:-}

x-env: &env
  SWARM: ${SWARM:-swarm}
  ROBOTS: "8"
  BYZANTINE: ${BYZANTINE:-2}
  ATTACK: ${ATTACK:-constant:9}
  MODE: ${MODE:-secured}
  SPEED: ${SPEED:-10}
  DURATION: ${DURATION:-forever}
  SEED: ${SEED:-1}
  SCENARIO: ${SCENARIO:-demo}
  PGO_INTERVAL: ${PGO_INTERVAL:-}
  PROXIMITY_FILTER: ${PROXIMITY_FILTER:-on}
  SIGNER_LIMIT: ${SIGNER_LIMIT:-}
  ROUTER: ${ROUTER:-tcp/router:7447}

# Every service but the genesis is a Zenoh client of the router: healthy once connected.
# The checks only read /proc (the dashboard's asks /healthz): cheap enough to run often, which
# keeps the start-up chain router -> recorder -> nodes -> simulator short.
x-client-health: &client-health
  interval: 3s
  timeout: 3s
  retries: 40

x-node: &node
  <<: *image
  environment: *env
  restart: on-failure
  # The recorder first (as `bftslam swarm` does), so that on `docker compose stop` the nodes
  # stop first and their final maps are recorded.
  depends_on:
    router:
      condition: service_healthy
    genesis:
      condition: service_completed_successfully
    recorder:
      condition: service_healthy
  healthcheck:
    <<: *client-health
    test: ["CMD", "bftslam-entrypoint", "health", "node"]

services:
  # Access control: the genesis service writes every identity's Zenoh credentials and the
  # router's rules into the shared volume (zenoh/, bftslam access; docs/security.md): robot i
  # may publish only under robot/i, only the simulator the clock, proximity, control, sensors
  # and ground truth; the recorder and the dashboard only subscribe and query.
  router:
    <<: *image
    command: ["router"]
    restart: on-failure
    volumes: [shared:/shared:ro]
    depends_on:
      genesis:
        condition: service_completed_successfully
    healthcheck:
      <<: *client-health
      test: ["CMD", "bftslam-entrypoint", "health", "router"]

  genesis:
    <<: *image
    command: ["genesis"]
    environment: *env
    volumes:
      - shared:/shared

  node0:
    <<: *node
    command: ["node", "0"]
    volumes: [node0:/data, shared:/shared:ro]
  node1:
    <<: *node
    command: ["node", "1"]
    volumes: [node1:/data, shared:/shared:ro]
  node2:
    <<: *node
    command: ["node", "2"]
    volumes: [node2:/data, shared:/shared:ro]
  node3:
    <<: *node
    command: ["node", "3"]
    volumes: [node3:/data, shared:/shared:ro]
  node4:
    <<: *node
    command: ["node", "4"]
    volumes: [node4:/data, shared:/shared:ro]
  node5:
    <<: *node
    command: ["node", "5"]
    volumes: [node5:/data, shared:/shared:ro]
  node6:
    <<: *node
    command: ["node", "6"]
    volumes: [node6:/data, shared:/shared:ro]
  node7:
    <<: *node
    command: ["node", "7"]
    volumes: [node7:/data, shared:/shared:ro]

  recorder:
    <<: *image
    command: ["recorder"]
    environment: *env
    restart: on-failure
    # SIGINT lets the recorder finish the MCAP file (its summary and index).
    stop_signal: SIGINT
    stop_grace_period: 30s
    volumes: [records:/records, shared:/shared:ro]
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      <<: *client-health
      test: ["CMD", "bftslam-entrypoint", "health", "recorder"]

  dashboard:
    <<: *image
    command: ["dashboard"]
    environment:
      <<: *env
      BFTSLAM_DASHBOARD_TOKEN: ${BFTSLAM_DASHBOARD_TOKEN:-}
    restart: on-failure
    ports:
      - "${DASHBOARD_BIND:-127.0.0.1}:${DASHBOARD_PORT:-8000}:8000"
    volumes: [shared:/shared:ro]
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      <<: *client-health
      test: ["CMD", "bftslam-entrypoint", "health", "dashboard"]

  simulator:
    <<: *image
    command: ["simulator"]
    environment: *env
    volumes: [shared:/shared:ro]
    # It waits for every node itself (--wait-for-nodes); the recorder and the dashboard must
    # hear the run metadata it publishes first.
    depends_on:
      genesis:
        condition: service_completed_successfully
      recorder:
        condition: service_healthy
      dashboard:
        condition: service_healthy
      node0: {condition: service_started}
      node1: {condition: service_started}
      node2: {condition: service_started}
      node3: {condition: service_started}
      node4: {condition: service_started}
      node5: {condition: service_started}
      node6: {condition: service_started}
      node7: {condition: service_started}
    healthcheck:
      <<: *client-health
      test: ["CMD", "bftslam-entrypoint", "health", "client"]

  # `docker compose up swarm`: everything above, then one progress line every 10 s.
  swarm:
    <<: *image
    command: ["watch", "--public", "http://localhost:${DASHBOARD_PORT:-8000}/"]
    depends_on:
      simulator:
        condition: service_started
      dashboard:
        condition: service_healthy
      node0: {condition: service_healthy}
      node1: {condition: service_healthy}
      node2: {condition: service_healthy}
      node3: {condition: service_healthy}
      node4: {condition: service_healthy}
      node5: {condition: service_healthy}
      node6: {condition: service_healthy}
      node7: {condition: service_healthy}

volumes:
  shared:
  records:
  node0:
  node1:
  node2:
  node3:
  node4:
  node5:
  node6:
  node7:
