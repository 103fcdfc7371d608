"""A Zenoh router in a Python process, for hosts without zenohd.

    python -m subcdm.orchestrator.deployment.router --listen tcp/0.0.0.0:7447
    python -m subcdm.orchestrator.deployment.router --config deploy/zenoh/router.json5 \\
        --dictionary deploy/secrets/router.txt

The same router the orchestrator embeds by default (zenoh-python's, which
supports the access control and user/password authentication of the deploy/
config), as a service of its own. ``--config`` takes a Zenoh JSON5 file such as
deploy/zenoh/router.json5 (zenohd's format); ``--listen`` replaces its listen
endpoints and ``--dictionary`` its usrpwd dictionary file. Runs until SIGTERM
or SIGINT; prints ``ready <endpoints>`` once it listens.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import threading

import zenoh

from subcdm.core.processes import set_on_signal
from subcdm.core.zenoh_session import make_config


def router_config(config_file=None, listen=(), dictionary=None, lease_ms=None) -> zenoh.Config:
    """The Zenoh config of this router: the file's (if any), router mode, and
    the given listen endpoints, usrpwd dictionary and lease on top."""
    conf = make_config(mode="router", listen=listen, config_file=config_file,
                       lease_ms=lease_ms or None)
    if dictionary:
        conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(dictionary))
    return conf


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m subcdm.orchestrator.deployment.router", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-c", "--config", help="Zenoh JSON5 config (e.g. deploy/zenoh/router.json5)")
    ap.add_argument("-l", "--listen", action="append", default=[],
                    help="endpoint to listen on (default: the config's, else tcp/[::]:7447)")
    ap.add_argument("--dictionary", help="usrpwd dictionary file (user:password lines)")
    ap.add_argument("--lease-ms", type=int)
    args = ap.parse_args(argv)
    listen = args.listen or ([] if args.config else ["tcp/[::]:7447"])
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, set_on_signal(stop))
    zenoh.init_log_from_env_or("error")      # RUST_LOG=debug etc. for Zenoh's own log
    session = zenoh.open(router_config(args.config, listen, args.dictionary, args.lease_ms))
    try:
        print("ready", " ".join(listen) or "(config endpoints)", flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
