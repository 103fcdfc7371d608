"""A Zenoh router in a Python process, for hosts without zenohd.

    python -m orchestrator.deployment.router --listen tcp/0.0.0.0:7447
    python -m orchestrator.deployment.router --config deploy/zenoh/router.json5 \\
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


def router_config(config_file=None, listen=(), dictionary=None, lease_ms=None) -> zenoh.Config:
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    conf.insert_json5("mode", '"router"')
    if not config_file:
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if dictionary:
        conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(dictionary))
    if lease_ms:
        conf.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    return conf


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orchestrator.deployment.router", description=__doc__,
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
        signal.signal(sig, lambda *_: stop.set())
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
