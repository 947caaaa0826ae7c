# Placeholder until the deploy issue: `docker compose up swarm` will build the images from
# deploy/Dockerfile and start a Zenoh router, the simulator, eight nodes, the recorder and the
# dashboard. For now, run the swarm with `make swarm`.
services: {}
