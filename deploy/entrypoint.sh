#!/bin/sh
# The container's role is its first argument; the rest goes to the program.
#
#   orchestrator ARGS  subcdm run --connect $SUBCDM_CONNECT --run-id $SUBCDM_RUN ARGS
#   world ARGS         python -m subcdm.world --run $SUBCDM_RUN ARGS
#   gate ARGS          python -m subcdm.world.gate_node --run $SUBCDM_RUN ARGS
#   agent ARGS         python -m subcdm.agent ARGS        (id: $SUBCDM_ROBOT_ID or --id)
#   agents ARGS        python -m subcdm.agent.launcher ARGS  (--ids 0-49 | --claim K)
#   router ARGS        python -m subcdm.orchestrator.deployment.router ARGS  (a router without zenohd;
#                      as root, like the eclipse/zenoh image, to read its dictionary)
#   -c CONFIG ...      the same router, given zenohd's arguments (a router image)
#   acl ARGS           python -m subcdm.orchestrator.deployment.acl ARGS     (router config, credentials)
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

# Started as root (compose, docker run): a compose secret is a bind mount of the
# host's file, mode 0600 and owned by the host's user, which uid 10001 cannot
# read. So root copies the credential file to a private tmpfs directory (memory,
# never the image's layers) owned by the run user, then drops to that user for
# good. The orchestrator writes its results as the owner of /results when that
# is not root (a directory the user made), else /results is given to the run
# user. Started as a user (Kubernetes: runAsUser 10001) nothing changes.
drop_root() {
  uid="${SUBCDM_UID:-10001}"
  gid="${SUBCDM_GID:-$uid}"
  if [ "$role" = orchestrator ] && [ -d /results ]; then
    if [ "$(stat -c %u /results)" != 0 ]; then
      uid="$(stat -c %u /results)"; gid="$(stat -c %g /results)"
    else
      chown "$uid:$gid" /results
    fi
  fi
  if [ -n "${SUBCDM_CREDENTIALS:-}" ] && [ -f "$SUBCDM_CREDENTIALS" ]; then
    dir="$(mktemp -d /dev/shm/subcdm.XXXXXX)"
    cp "$SUBCDM_CREDENTIALS" "$dir/credentials"
    chmod 0600 "$dir/credentials"
    chown -R "$uid:$gid" "$dir"
    export SUBCDM_CREDENTIALS="$dir/credentials"
  fi
  export HOME=/home/subcdm
  exec setpriv --reuid="$uid" --regid="$gid" --clear-groups --no-new-privs -- "$0" "$role" "$@"
}
if [ "$(id -u)" = 0 ]; then
  case "$role" in orchestrator|world|gate|agent|agents) drop_root "$@" ;; esac
fi

case "$role" in
  orchestrator)
    need_run; need_connect
    exec subcdm run --connect "${SUBCDM_CONNECT%%,*}" --run-id "$SUBCDM_RUN" "$@" ;;
  world)
    need_run; need_connect
    exec python -m subcdm.world --run "$SUBCDM_RUN" "$@" ;;
  gate)
    need_run; need_connect
    exec python -m subcdm.world.gate_node --run "$SUBCDM_RUN" "$@" ;;
  agent)
    need_run; need_connect
    # one robot per container: the container is the claimant, so a restarted
    # container claims its own id again (orchestrator/deployment/claims.py).
    # Its nonce is random, made once and kept in this file (agent/identity.py
    # claimant_nonce), not derived from the host name: another holder of the
    # claim credential could guess that and take this robot's id and password.
    SUBCDM_CLAIM_NONCE_FILE="${SUBCDM_CLAIM_NONCE_FILE:-${TMPDIR:-/tmp}/subcdm-claim-nonce}"
    export SUBCDM_CLAIM_NONCE_FILE
    exec python -m subcdm.agent "$@" ;;
  agents)
    need_run; need_connect
    exec python -m subcdm.agent.launcher "$@" ;;
  router)
    exec python -m subcdm.orchestrator.deployment.router "$@" ;;
  acl)
    exec python -m subcdm.orchestrator.deployment.acl "$@" ;;
  help|-h|--help)
    sed -n '2,15p' "$0"
    exit 0 ;;
  -*)
    # zenohd's arguments (-c CONFIG ...), as compose.yaml gives the router image:
    # this image stands in for a router image with the Python router
    exec python -m subcdm.orchestrator.deployment.router "$role" "$@" ;;
  *)
    exec "$role" "$@" ;;
esac
