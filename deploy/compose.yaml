# A SubCDM run in containers: a Zenoh router (by default the official
# eclipse/zenoh image; SUBCDM_ROUTER_IMAGE replaces it, e.g. by the zenohd image
# deploy/containers.sh builds where no registry is reachable), with the
# access-control config of zenoh/router.json5; the world, the range gate, the
# orchestrator, and SUBCDM_AGENT_CONTAINERS robot containers of
# SUBCDM_ROBOTS_PER_CONTAINER robot processes each (agent.launcher). Every
# process authenticates with its own credential, given as a compose secret.
#
#   python -m orchestrator.deployment.acl secrets --robots 100 --out deploy/secrets   # once
#   docker compose -f deploy/compose.yaml up --build                      # 100 robots, 100 containers
#   SUBCDM_ROBOTS=20 SUBCDM_AGENT_CONTAINERS=4 SUBCDM_ROBOTS_PER_CONTAINER=5 \
#       docker compose -f deploy/compose.yaml up
#   deploy/containers.sh up     # the same with podman and images built here
#
# SUBCDM_ROBOTS must equal SUBCDM_AGENT_CONTAINERS x SUBCDM_ROBOTS_PER_CONTAINER
# (plus any robots started elsewhere). Robots on another machine (same image,
# only the router's address):
#   SUBCDM_ROUTER=tcp/<router host>:7447 docker compose -f deploy/compose.yaml \
#       up --no-deps agent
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
    image: ${SUBCDM_ROUTER_IMAGE:-eclipse/zenoh:1.10.2}
    command: ["-c", "/etc/zenoh/router.json5"]
    ports:
      # the only listening port of a run; e.g. SUBCDM_ROUTER_PUBLISH=127.0.0.1:7447
      - "${SUBCDM_ROUTER_PUBLISH:-7447}:7447"
    volumes:
      - ./zenoh/router.json5:/etc/zenoh/router.json5:ro
    secrets:
      # where router.json5 tells the router to read its user/password dictionary
      - source: router
        target: /etc/zenoh/credentials.txt
    restart: unless-stopped

  orchestrator:
    <<: *subcdm
    # flags override the run config file (deploy/run.toml: any config key)
    command:
      - orchestrator
      - --external-agents
      - --external-world
      - --config
      - /etc/subcdm/run.toml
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
      - ${SUBCDM_RUN_CONFIG:-./run.toml}:/etc/subcdm/run.toml:ro
      - ${SUBCDM_RESULTS:-./results}:/results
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

  # Robot containers: each runs SUBCDM_ROBOTS_PER_CONTAINER robot processes
  # (one OS process per robot) that claim free robot ids, and each id's
  # password, from the orchestrator, so replicas need no numbering and hold
  # only the claim credential.
  agent:
    <<: *subcdm
    command: ["agents", "--claim", "${SUBCDM_ROBOTS_PER_CONTAINER:-1}"]
    environment:
      <<: *env
      SUBCDM_CREDENTIALS: /run/secrets/claim
    secrets: [claim]
    deploy:
      mode: replicated
      replicas: ${SUBCDM_AGENT_CONTAINERS:-100}
    depends_on: [router]

secrets:
  router:
    file: ${SUBCDM_SECRETS:-./secrets}/router.txt
  orchestrator:
    file: ${SUBCDM_SECRETS:-./secrets}/orchestrator.txt
  world:
    file: ${SUBCDM_SECRETS:-./secrets}/world.txt
  gate:
    file: ${SUBCDM_SECRETS:-./secrets}/gate.txt
  claim:
    file: ${SUBCDM_SECRETS:-./secrets}/claim.txt
