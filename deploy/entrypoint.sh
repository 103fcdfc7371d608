#!/bin/sh
# The container's role is its first argument; the rest goes to the program.
#
#   orchestrator ARGS  subcdm run --connect $SUBCDM_CONNECT --run-id $SUBCDM_RUN ARGS
#   world ARGS         python -m world --run $SUBCDM_RUN ARGS
#   gate ARGS          python -m world.gate_node --run $SUBCDM_RUN ARGS
#   agent ARGS         python -m agent ARGS        (id: $SUBCDM_ROBOT_ID or --id)
#   agents ARGS        python -m agent.launcher ARGS  (--ids 0-49 | --claim K)
#   router ARGS        python -m orchestrator.deployment.router ARGS  (a router without zenohd)
#   acl ARGS           python -m orchestrator.deployment.acl ARGS     (router config, credentials)
#   anything else      run as a command
# Every role reads SUBCDM_CONNECT (router endpoint) and SUBCDM_CREDENTIALS /
# SUBCDM_PASSWORD; see deploy/README.md.
set -eu
role="${1:-help}"
[ "$#" -gt 0 ] && shift

need_run() {
  if [ -z "${SUBCDM_RUN:-}" ]; then
    echo "subcdm-entrypoint: $role needs SUBCDM_RUN (the run id)" >&2
    exit 2
  fi
}
need_connect() {
  if [ -z "${SUBCDM_CONNECT:-}" ]; then
    echo "subcdm-entrypoint: $role needs SUBCDM_CONNECT (e.g. tcp/router:7447)" >&2
    exit 2
  fi
}

case "$role" in
  orchestrator)
    need_run; need_connect
    exec subcdm run --connect "${SUBCDM_CONNECT%%,*}" --run-id "$SUBCDM_RUN" "$@" ;;
  world)
    need_run; need_connect
    exec python -m world --run "$SUBCDM_RUN" "$@" ;;
  gate)
    need_run; need_connect
    exec python -m world.gate_node --run "$SUBCDM_RUN" "$@" ;;
  agent)
    need_run; need_connect
    # one robot per container: the container is the claimant, so a restarted
    # container claims its own id again (orchestrator/deployment/claims.py)
    SUBCDM_CLAIM_NONCE="${SUBCDM_CLAIM_NONCE:-claimant-${HOSTNAME:-$(hostname)}}"
    export SUBCDM_CLAIM_NONCE
    exec python -m agent "$@" ;;
  agents)
    need_run; need_connect
    exec python -m agent.launcher "$@" ;;
  router)
    exec python -m orchestrator.deployment.router "$@" ;;
  acl)
    exec python -m orchestrator.deployment.acl "$@" ;;
  help|-h|--help)
    sed -n '2,13p' "$0"
    exit 0 ;;
  *)
    exec "$role" "$@" ;;
esac
