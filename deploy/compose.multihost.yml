# Override for a swarm over several Docker hosts: publish the router's port so that node
# containers on other machines can reach it (see docs/deploy.md, "Several hosts with Docker").
#
#   docker compose -f docker-compose.yml -f deploy/compose.multihost.yml up -d router ...
#
# ROUTER_BIND [0.0.0.0] and ROUTER_PORT [7447]: where the router is published on this host.
# Open that TCP port in the host's firewall for the robots' machines only.
services:
  router:
    ports:
      - "${ROUTER_BIND:-0.0.0.0}:${ROUTER_PORT:-7447}:7447"
