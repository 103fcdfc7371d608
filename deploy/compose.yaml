# A SubCDM run in containers: a Zenoh router (the official eclipse/zenoh image,
# with the access-control config of zenoh/router.json5), the world, the range
# gate, the orchestrator and a scalable number of robot processes.
#
#   python -m orchestrator.deployment.acl secrets --robots 100 --out deploy/secrets   # once
#   docker compose -f deploy/compose.yaml up --build
#   SUBCDM_ROBOTS=20 docker compose -f deploy/compose.yaml up --scale agent=20
#
# Robots on another machine (same image, only the router's address):
#   SUBCDM_ROUTER=tcp/<router host>:7447 docker compose -f deploy/compose.yaml \
#       up --no-deps --scale agent=50 agent
# See deploy/README.md (ports, environment variables, threat model).
name: subcdm

x-subcdm: &subcdm
  image: ${SUBCDM_IMAGE:-subcdm:latest}
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  restart: "no"
  init: true

x-env: &env
  SUBCDM_CONNECT: ${SUBCDM_ROUTER:-tcp/router:7447}
  SUBCDM_RUN: ${SUBCDM_RUN:-swarm-1}
  # processes may start long before the orchestrator serves the run's config
  SUBCDM_CONFIG_TIMEOUT_S: "600"

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    ports:
      - "7447:7447"
    volumes:
      - ./zenoh/router.json5:/etc/zenoh/router.json5:ro
      - ./secrets/router.txt:/etc/zenoh/credentials.txt:ro
    restart: unless-stopped

  orchestrator:
    <<: *subcdm
    command:
      - orchestrator
      - --external-agents
      - --external-world
      - --robots
      - "${SUBCDM_ROBOTS:-100}"
      - --strategy
      - "${SUBCDM_STRATEGY:-distributed}"
      - --black
      - "${SUBCDM_BLACK:-0.44}"
      - --seed
      - "${SUBCDM_SEED:-7}"
      - --start-timeout
      - "600"
      - --out
      - /results
      - --quiet
    environment:
      <<: *env
      SUBCDM_CREDENTIALS: /run/secrets/orchestrator
    secrets: [orchestrator]
    volumes:
      - ./results:/results
    depends_on: [router]

  world:
    <<: *subcdm
    command: ["world"]
    environment:
      <<: *env
      SUBCDM_CREDENTIALS: /run/secrets/world
    secrets: [world]
    depends_on: [router]

  gate:
    <<: *subcdm
    command: ["gate"]
    environment:
      <<: *env
      SUBCDM_CREDENTIALS: /run/secrets/gate
    secrets: [gate]
    depends_on: [router]

  # One robot process per container; each claims a free robot id (and that
  # robot's password) from the orchestrator, so replicas need no numbering.
  agent:
    <<: *subcdm
    command: ["agent"]
    environment:
      <<: *env
      SUBCDM_ROBOT_ID: claim
      SUBCDM_CREDENTIALS: /run/secrets/claim
    secrets: [claim]
    deploy:
      replicas: ${SUBCDM_ROBOTS:-100}
    depends_on: [router]

secrets:
  orchestrator:
    file: ./secrets/orchestrator.txt
  world:
    file: ./secrets/world.txt
  gate:
    file: ./secrets/gate.txt
  claim:
    file: ./secrets/claim.txt
