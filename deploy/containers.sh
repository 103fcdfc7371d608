#!/usr/bin/env bash
# The container deployment on one machine with podman, no registry needed:
#
#   deploy/containers.sh deps    # apt-get install podman, runc, mmdebstrap, ... (root, Debian 12)
#   deploy/containers.sh build   # base image, wheels, the subcdm image and a zenohd router image
#   deploy/containers.sh build --with PATH   # ... with a strategy plugin installed (repeatable;
#                                # PATH: a Python project directory or a .whl)
#   deploy/containers.sh up      # credentials (once), then podman-compose -f deploy/compose.yaml up -d
#   deploy/containers.sh test    # build, a lock-step run in containers == the in-process engine, down
#   deploy/containers.sh down    # podman-compose down: no container, network or volume left
#   deploy/containers.sh status | logs [SERVICE] | compose ARGS...
#
# Caches (outside the clone, reused by every run and by CI on the same machine),
# under ${SUBCDM_CACHE:-~/.cache/subcdm}:
#   images/subcdm-base-<suite>-<key>.tar   the base image's Debian root file system (mmdebstrap;
#                           the key hashes suite, variant and package list)
#   wheels-<key>/           the wheels of the project's dependencies (the key hashes
#                           pyproject.toml's dependencies and the image's Python)
#   zenohd-<version>-linger0/bin/zenohd   built by deploy/build-zenohd.sh (cargo)
# podman's own storage keeps the images; a missing one is re-imported or rebuilt
# from the caches in seconds.
#
# Variables: SUBCDM_IMAGE (localhost/subcdm:latest), SUBCDM_ROUTER_IMAGE
# (localhost/subcdm-zenohd:<version>: the zenohd of build-zenohd.sh; compose.yaml
# defaults to the official eclipse/zenoh image when the variable is unset),
# SUBCDM_PROJECT (compose project name, subcdm), SUBCDM_SECRETS (deploy/secrets),
# SUBCDM_RESULTS (deploy/results), and compose.yaml's own (deploy/README.md).
# PYTHON: the Python that runs subcdm.orchestrator.deployment.acl and pip download (default: .venv's).
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(dirname "$HERE")"
CACHE="${SUBCDM_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/subcdm}"
export CONTAINERS_CONF="${CONTAINERS_CONF:-$HERE/podman/containers.conf}"
if [[ -z "${PYTHON:-}" ]]; then
  if [[ -x "$ROOT/.venv/bin/python" ]]; then PYTHON="$ROOT/.venv/bin/python"; else PYTHON=python3; fi
fi

SUITE="${SUBCDM_BASE_SUITE:-bookworm}"
BASE_PACKAGES="python3,python3-venv"
APT_PACKAGES=(podman runc mmdebstrap netavark aardvark-dns catatonit iptables)

zenohd_version() {
  "$PYTHON" -c 'from importlib.metadata import version; print(version("eclipse-zenoh"))'
}

export SUBCDM_IMAGE="${SUBCDM_IMAGE:-localhost/subcdm:latest}"
export SUBCDM_ROUTER_IMAGE="${SUBCDM_ROUTER_IMAGE:-localhost/subcdm-zenohd:$(zenohd_version 2>/dev/null || echo unknown)}"
export SUBCDM_PROJECT="${SUBCDM_PROJECT:-subcdm}"
export SUBCDM_SECRETS="${SUBCDM_SECRETS:-$HERE/secrets}"
export SUBCDM_RESULTS="${SUBCDM_RESULTS:-$HERE/results}"

log() { echo "containers.sh: $*" >&2; }
die() { echo "containers.sh: $*" >&2; exit 2; }
# every podman call here runs with CONTAINERS_CONF (above)
pm() { podman "$@"; }

key() { printf '%s' "$*" | sha256sum | cut -c1-12; }

base_image() { echo "localhost/subcdm-base:$SUITE-$(key "$SUITE minbase $BASE_PACKAGES")"; }

# -- deps ----------------------------------------------------------------------
cmd_deps() {
  local missing=()
  for p in "${APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if ((${#missing[@]} == 0)); then
    return 0
  fi
  command -v apt-get >/dev/null || die "needs apt-get (Debian 12) to install: ${missing[*]}"
  [[ $(id -u) == 0 ]] || die "run as root to install: ${missing[*]} (or: sudo apt-get install ${missing[*]})"
  log "apt-get install ${missing[*]}"
  DEBIAN_FRONTEND=noninteractive apt-get update -q >&2
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}" >&2
}

# -- build -----------------------------------------------------------------------
build_base() {
  local image tar
  image="$(base_image)"
  if pm image exists "$image"; then
    return 0
  fi
  tar="$CACHE/images/$(basename "${image/:/-}").tar"
  mkdir -p "$CACHE/images"
  exec 8>"$CACHE/images/.lock"
  flock 8
  if [[ ! -s "$tar" ]]; then
    local t0=$SECONDS
    log "base image: mmdebstrap --variant=minbase --include=$BASE_PACKAGES $SUITE (several minutes, once) ..."
    mmdebstrap --quiet --format=tar --variant=minbase --include="$BASE_PACKAGES" \
      --dpkgopt='path-exclude=/usr/share/doc/*' --dpkgopt='path-exclude=/usr/share/man/*' \
      --dpkgopt='path-exclude=/usr/share/locale/*' \
      --customize-hook='rm -rf "$1"/var/lib/apt/lists/* "$1"/var/cache/apt/*' \
      "$SUITE" "$tar.partial" >&2
    mv "$tar.partial" "$tar"
    log "base image: root file system in $((SECONDS - t0)) s: $tar"
  fi
  pm import --quiet --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    "$tar" "$image" >/dev/null
  flock -u 8
}

# The wheels of the project's dependencies for the image's Python (Debian's
# 3.11 on x86_64, glibc 2.36), with the cluster extra (Dask, as the Dockerfile
# installs it), and setuptools to build the project itself.
requirements() {
  "$PYTHON" - "$ROOT/pyproject.toml" <<'PY'
import sys, tomllib
project = tomllib.load(open(sys.argv[1], "rb"))
print("\n".join(project["project"]["dependencies"] + project["project"]["optional-dependencies"]["cluster"]
                + project["build-system"]["requires"] + ["wheel"]))
PY
}

# pip download for the image's Python: pip takes the platform tags literally,
# so every manylinux one glibc 2.36 runs
pip_download_for_image() {
  local dest="$1" platforms=() v
  shift
  for v in $(seq 36 -1 17); do platforms+=(--platform "manylinux_2_${v}_x86_64"); done
  platforms+=(--platform manylinux2014_x86_64 --platform manylinux2010_x86_64 --platform manylinux1_x86_64)
  "$PYTHON" -m pip download --quiet --dest "$dest" --only-binary=:all: \
    --python-version 3.11 --implementation cp --abi cp311 "${platforms[@]}" "$@" >&2
}

build_wheels() {
  local reqs dir
  reqs="$(requirements)"
  dir="$CACHE/wheels-$(key "$reqs cp311 manylinux_2_36_x86_64")"
  mkdir -p "$CACHE"
  exec 7>"$CACHE/wheels.lock"
  flock 7
  if [[ ! -f "$dir/.complete" ]]; then
    local t0=$SECONDS
    log "wheels: pip download into $dir ..."
    rm -rf "$dir.partial"
    mkdir -p "$dir.partial"
    printf '%s\n' "$reqs" > "$dir.partial/requirements.txt"
    pip_download_for_image "$dir.partial" -r "$dir.partial/requirements.txt"
    touch "$dir.partial/.complete"
    rm -rf "$dir"
    mv "$dir.partial" "$dir"
    log "wheels: $(ls "$dir" | grep -c '\.whl$') in $((SECONDS - t0)) s"
  fi
  flock -u 7
  WHEELS="$dir"
}

# build_image [IIDFILE]: tagged SUBCDM_IMAGE, or (with plugins to add on top)
# untagged, its id in IIDFILE, so a failed plugin layer leaves the tag as it was
build_image() {
  local t0=$SECONDS out=(-t "$SUBCDM_IMAGE")
  [[ -n "${1:-}" ]] && out=(--iidfile "$1")
  log "image $SUBCDM_IMAGE (podman build; cached layers are reused) ..."
  pm build --quiet --pull=never -f "$HERE/Dockerfile" "${out[@]}" \
    --build-arg BASE="$(base_image)" --build-arg PIP_NO_INDEX=1 --build-arg PIP_FIND_LINKS=/wheels \
    --volume "$WHEELS:/wheels:ro" "$ROOT" >/dev/null
  log "image $SUBCDM_IMAGE in $((SECONDS - t0)) s"
}

need_python() {
  "$PYTHON" -c 'import zenoh, orchestrator' 2>/dev/null \
    || die "$PYTHON lacks the project (set up .venv: pip install -e '.[test]', or set PYTHON)"
}

build_router_image() {
  local bin ctx
  [[ "$SUBCDM_ROUTER_IMAGE" == localhost/subcdm-zenohd:* ]] || return 0
  if ! command -v cargo >/dev/null && [[ ! -x "$HOME/.cargo/bin/cargo" ]] \
      && ! PYTHON="$PYTHON" "$HERE/build-zenohd.sh" --check >/dev/null 2>&1; then
    die "no cargo to build zenohd: install Rust, or use the Python router of the subcdm image: SUBCDM_ROUTER_IMAGE=$SUBCDM_IMAGE"
  fi
  bin="$(PYTHON="$PYTHON" "$HERE/build-zenohd.sh" | tail -n 1)"
  ctx="$(mktemp -d)"
  cp "$bin" "$ctx/zenohd"
  pm build --quiet --pull=never -f "$HERE/zenohd.Dockerfile" -t "$SUBCDM_ROUTER_IMAGE" \
    --build-arg BASE="$(base_image)" "$ctx" >/dev/null
  rm -rf "$ctx"
  log "router image $SUBCDM_ROUTER_IMAGE ($bin)"
}

# --with PATH: strategy plugins (issue 19) on top of the plain image, under the
# same tag, so compose, Kubernetes and Dask workers run them unchanged. A PATH
# is a Python project directory (copied in and built inside the image, with
# the image's setuptools: nothing to build on this machine) or a .whl. The
# plugins' own dependencies, other than this project, are downloaded here for
# the image's Python; pip installs offline inside; then every strategy the
# image knows is loaded, so a plugin that cannot be imported fails the build.
build_plugins() {
  local base_id="$1" ctx p name items=()
  shift
  ctx="$(mktemp -d)"
  trap 'rm -rf "$ctx"' EXIT       # whatever fails below (the script then exits)
  mkdir "$ctx/plugins" "$ctx/src"
  for p in "$@"; do
    if [[ "$p" == *.whl && -f "$p" ]]; then
      cp "$p" "$ctx/plugins/"
      items+=("/tmp/plugins/$(basename "$p")")
    else                               # a project directory (cmd_build checked)
      name="$(basename "$(cd "$p" && pwd)")"
      [[ ! -e "$ctx/src/$name" ]] || die "build --with: two plugins named $name"
      tar -C "$p" --exclude=.git --exclude=__pycache__ --exclude='*.egg-info' --exclude=build \
        --exclude=dist --exclude=.venv -cf - . | (mkdir "$ctx/src/$name" && tar -C "$ctx/src/$name" -xf -)
      items+=("/tmp/src/$name")
    fi
  done
  # their requirements (a project's [project] dependencies, a wheel's
  # Requires-Dist), without this project itself: the image has it
  "$PYTHON" - "$ctx" > "$ctx/requirements.txt" <<'PY'
import email.parser, glob, os, re, sys, tomllib, zipfile
reqs = []
for whl in glob.glob(os.path.join(sys.argv[1], "plugins", "*.whl")):
    with zipfile.ZipFile(whl) as z:
        meta = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        reqs += email.parser.Parser().parsestr(z.read(meta).decode()).get_all("Requires-Dist") or []
for proj in glob.glob(os.path.join(sys.argv[1], "src", "*", "pyproject.toml")):
    with open(proj, "rb") as fh:
        reqs += tomllib.load(fh).get("project", {}).get("dependencies", [])
for req in reqs:
    name = re.split(r"[\s\[<>=!~;(]", req, maxsplit=1)[0]
    if "extra ==" not in req and re.sub(r"[-_.]+", "-", name).lower() != "subcdm":
        print(req)
PY
  if [[ -s "$ctx/requirements.txt" ]]; then
    log "plugins: their dependencies: $(paste -sd ' ' "$ctx/requirements.txt")"
    pip_download_for_image "$ctx/plugins" -r "$ctx/requirements.txt" --find-links "$WHEELS" \
      || die "build --with: cannot download the plugins' dependencies (above)"
  fi
  printf '%s\n' "${items[@]}" > "$ctx/plugins.txt"
  local t0=$SECONDS
  pm build --quiet --pull=never -f "$HERE/plugins.Dockerfile" -t "$SUBCDM_IMAGE" \
    --build-arg IMAGE="$base_id" --label "io.subcdm.plugins=$*" \
    --volume "$WHEELS:/wheels:ro" "$ctx" >/dev/null \
    || die "build --with: the plugin layer failed (above): $*; $SUBCDM_IMAGE is unchanged"
  rm -rf "$ctx"
  trap - EXIT
  log "image $SUBCDM_IMAGE with the plugins $* in $((SECONDS - t0)) s"
}

cmd_build() {
  local plugins=()
  while (($#)); do
    case "$1" in
      --with) [[ $# -ge 2 ]] || die "build --with needs a PATH"; plugins+=("$2"); shift 2 ;;
      --with=*) plugins+=("${1#--with=}"); shift ;;
      *) die "build: unknown option $1 (build [--with PATH]...)" ;;
    esac
  done
  local p
  for p in "${plugins[@]}"; do        # before anything is built
    [[ ( "$p" == *.whl && -f "$p" ) || -f "$p/pyproject.toml" || -f "$p/setup.py" ]] \
      || die "build --with $p: not a Python project (no pyproject.toml or setup.py there) nor a .whl file"
  done
  need_python
  cmd_deps
  build_base
  build_wheels
  if ((${#plugins[@]})); then
    local iid
    iid="$(mktemp)"
    build_image "$iid"
    build_plugins "$(cat "$iid")" "${plugins[@]}"
    rm -f "$iid"
  else
    build_image
  fi
  build_router_image
}

# -- up / down -------------------------------------------------------------------
compose() {
  local pc
  pc="$(command -v podman-compose || true)"
  [[ -n "$pc" ]] || pc="$ROOT/.venv/bin/podman-compose"
  [[ -x "$pc" ]] || die "podman-compose not found (pip install podman-compose)"
  "$pc" --no-ansi -p "$SUBCDM_PROJECT" -f "$HERE/compose.yaml" "$@"
}

# Fresh credentials only where there are none at all: a robot-only machine
# holds just claim.txt (deploy/README.md), and must not get a new set.
secrets() {
  if ! compgen -G "$SUBCDM_SECRETS/*.txt" >/dev/null; then
    local robots="${SUBCDM_ROBOTS:-100}"
    if (( robots < 100 )); then robots=100; fi   # as many as the router config covers
    (cd "$ROOT" && "$PYTHON" -m subcdm.orchestrator.deployment.acl secrets --robots "$robots" --out "$SUBCDM_SECRETS")
  fi
}

cmd_up() {
  need_python
  # (a robot-only machine, `up --no-deps agent`, needs no router image)
  local router=1
  [[ " $* " == *" --no-deps "* ]] && router=0
  if ! pm image exists "$SUBCDM_IMAGE" || { ((router)) && [[ "$SUBCDM_ROUTER_IMAGE" == localhost/* ]] \
      && ! pm image exists "$SUBCDM_ROUTER_IMAGE"; }; then
    cmd_build
  fi
  secrets
  # the committed router config covers robots 0..99; for more, one from subcdm.orchestrator.deployment.acl
  local robots="${SUBCDM_ROBOTS:-100}"
  if (( robots > 100 )) && [[ -z "${SUBCDM_ROUTER_CONFIG:-}" ]]; then
    export SUBCDM_ROUTER_CONFIG="$SUBCDM_SECRETS/router-$robots.json5"
    (cd "$ROOT" && "$PYTHON" -m subcdm.orchestrator.deployment.acl router-config --robots "$robots") > "$SUBCDM_ROUTER_CONFIG"
  fi
  mkdir -p "$SUBCDM_RESULTS"
  compose up -d "$@"
}

# Every container, network and volume of the project, by podman-compose's label.
leftovers() {
  local label="io.podman.compose.project=$SUBCDM_PROJECT"
  pm ps -a --filter "label=$label" --format '{{.Names}}'
  pm network ls --filter "label=$label" --format '{{.Name}}'
  pm volume ls --filter "label=$label" --format '{{.Name}}'
}

cmd_down() {
  compose down -v --timeout 5 "$@" >&2 || true
  local left
  left="$(leftovers)"
  if [[ -n "$left" ]]; then
    log "down: left behind: $left"
    return 1
  fi
}
# -- main ------------------------------------------------------------------------
main() {
  local cmd="${1:-help}"
  [[ $# -gt 0 ]] && shift
  case "$cmd" in
    deps) cmd_deps ;;
    build) cmd_build "$@" ;;
    up) cmd_up "$@" ;;
    down) cmd_down "$@" ;;
    status) compose ps "$@" ;;
    logs) compose logs "$@" ;;
    compose) compose "$@" ;;
    test) cd "$ROOT" && exec "$PYTHON" -m pytest -q -s tests/test_deploy_containers.py "$@" ;;
    help|-h|--help) sed -n '2,11p' "$0" ;;
    *) die "unknown command $cmd (deps|build|up|test|down|status|logs|compose)" ;;
  esac
}

main "$@"
