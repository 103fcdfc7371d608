#!/usr/bin/env bash
# Build (once) and cache the zenohd router matching the eclipse-zenoh Python package.
#
#   deploy/build-zenohd.sh            # prints the path of the cached zenohd binary
#   deploy/build-zenohd.sh --check    # only if already built (exit 1 if not)
#   ZENOHD_VERSION=1.10.2 deploy/build-zenohd.sh
#
# zenohd is not on PyPI or Debian; `cargo install` builds it from crates.io
# (about 8 minutes on 2 idle cores). The binary is cached under
# ${SUBCDM_CACHE:-~/.cache/subcdm}/zenohd-<version>/bin/zenohd and reused; the
# cargo target directory is kept next to it, so a rebuild is incremental.
# Only the last line of stdout is the binary's path; progress goes to stderr.
#
# TCP linger: zenoh sets SO_LINGER on its TCP links (10 s, a compile-time
# constant, zenoh-link-tcp's TCP_LINGER_TIMEOUT). When a router drops a link
# whose peer is unreachable (a cut network), closing the socket then blocks
# one of its few RX threads for up to 10 s, and the leases of the other robots
# behind the same cut expire only when that is over: measured, 2-4 of 10 cut
# robots seen gone after the 1 s lease, the rest only 10 s later or when the
# link came back. This build sets it to ${SUBCDM_ZENOHD_TCP_LINGER_S:-0} s
# (an abortive close, which a router can afford: its peers reconnect).
set -euo pipefail

PYTHON="${PYTHON:-python3}"
if [[ -z "${ZENOHD_VERSION:-}" ]]; then
  ZENOHD_VERSION="$("$PYTHON" - <<'PY' 2>/dev/null || true
from importlib.metadata import version
print(version("eclipse-zenoh"))
PY
)"
fi
if [[ -z "${ZENOHD_VERSION}" ]]; then
  echo "build-zenohd: cannot find eclipse-zenoh's version; set ZENOHD_VERSION or PYTHON" >&2
  exit 2
fi
LINGER="${SUBCDM_ZENOHD_TCP_LINGER_S:-0}"

CACHE="${SUBCDM_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/subcdm}"
ROOT="$CACHE/zenohd-$ZENOHD_VERSION"
[[ "$LINGER" == "10" ]] || ROOT="$ROOT-linger$LINGER"
BIN="$ROOT/bin/zenohd"

if [[ -x "$BIN" ]]; then
  echo "$BIN"
  exit 0
fi
if [[ "${1:-}" == "--check" ]]; then
  echo "build-zenohd: $BIN is not built yet" >&2
  exit 1
fi

if ! command -v cargo >/dev/null 2>&1; then
  [[ -x "$HOME/.cargo/bin/cargo" ]] && PATH="$HOME/.cargo/bin:$PATH"
fi
if ! command -v cargo >/dev/null 2>&1; then
  echo "build-zenohd: cargo not found (install Rust from https://rustup.rs)" >&2
  exit 2
fi

mkdir -p "$CACHE"
# One build at a time (a concurrent caller waits for the first one).
exec 9>"$CACHE/zenohd-$ZENOHD_VERSION.lock"
flock 9
if [[ -x "$BIN" ]]; then
  echo "$BIN"
  exit 0
fi

start=$(date +%s)
echo "build-zenohd: cargo install zenohd --version $ZENOHD_VERSION (TCP linger $LINGER s; ~8 min) ..." >&2
TCP_LINGER_TIMEOUT="$LINGER" cargo install zenohd --version "=$ZENOHD_VERSION" --locked \
  --root "$ROOT.partial" --target-dir "$CACHE/cargo-target" >&2
rm -rf "$ROOT"
mv "$ROOT.partial" "$ROOT"
echo "build-zenohd: built in $(( $(date +%s) - start )) s" >&2
echo "$BIN"
