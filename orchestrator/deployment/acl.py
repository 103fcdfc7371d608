"""Zenoh access control for a run on a shared network: the router config of
deploy/zenoh/router.json5 and the credentials that go with it.

Every process authenticates with Zenoh user/password (usrpwd); the router's
ACL (default deny) lets each user do only what its role needs, on the key
expressions of core/protocol.py (prefix ``subcdm/<run>``):

| user          | may publish (put)                         | may receive (subscribe)            |
|---------------|-------------------------------------------|------------------------------------|
| orchestrator  | everything under subcdm/** (ctl, event)   | everything                         |
| world         | robot/*/sense, world/poses|state|status    | robot/*/cmd, ctl; agents' liveliness |
| gate          | robot/*/inbox, gate/status                | robot/*/tx, world/poses, ctl; liveliness |
| robot-<i>     | robot/<i>/cmd, robot/<i>/tx, robot/<i>/status | robot/<i>/sense, robot/<i>/inbox, ctl |
| claim         | nothing; may only query ``claim``         | the claim reply                    |

plus: world, gate and robots query ``config``; each declares only its own
liveliness token (``alive/<kind>/<id>``). Only the orchestrator can write
``ctl`` or serve ``config`` and ``claim``.

Matching is by key-expression inclusion, and under default deny even the
router's *egress* declarations need allowing: a Zenoh client sends a put only
when it knows of a matching subscriber, so each publisher is told of the
subscriptions on what its role publishes (the ``*-matching`` rules); without
them its first messages got through and later ones were dropped at the source
(measured). A new subscriber (e.g. a recorder on ``subcdm/**``) needs its own
user and rules.

    python -m orchestrator.deployment.acl router-config --robots 100 > deploy/zenoh/router.json5
    python -m orchestrator.deployment.acl secrets --robots 100 --out deploy/secrets
    python -m orchestrator.deployment.acl subset deploy/secrets/router.txt --ids 0-49 > host-a.txt
"""
from __future__ import annotations

import argparse
import json
import os
import secrets
import sys

MESSAGES = ("put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
            "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")
ROLE_USERS = ("orchestrator", "world", "gate", "claim")
DICTIONARY = "/etc/zenoh/credentials.txt"   # where the router image reads its dictionary


def robot_user(i: int) -> str:
    return f"robot-{i}"


def users(robots: int) -> list:
    return list(ROLE_USERS) + [robot_user(i) for i in range(robots)]


def _rule(rid, messages, flows, keys):
    return {"id": rid, "messages": list(messages), "flows": list(flows),
            "permission": "allow", "key_exprs": list(keys)}


def acl(robots: int, run: str = "*") -> dict:
    """The ``access_control`` section for robots 0..robots-1 (run ``run``, or any)."""
    p = f"subcdm/{run}"
    rules = [
        _rule("orchestrator-all", MESSAGES, ("ingress", "egress"), ["subcdm/**"]),
        # what world, gate and robots share: the run's config, and ctl to follow
        _rule("config-query", ["query"], ["ingress"], [f"{p}/config"]),
        _rule("config-reply", ["reply"], ["egress"], [f"{p}/config"]),
        # A client sends a put only if it knows of a matching subscriber (and
        # a query only to a known queryable): the router must tell it of the
        # subscriptions (queryables) its role serves, or it drops its own data.
        _rule("config-matching", ["declare_queryable"], ["egress"], [f"{p}/config"]),
        _rule("ctl-subscribe", ["declare_subscriber"], ["ingress"], [f"{p}/ctl"]),
        _rule("ctl-receive", ["put"], ["egress"], [f"{p}/ctl"]),
        # world and gate watch the robots' liveliness
        _rule("agents-liveliness-watch", ["declare_liveliness_subscriber", "liveliness_query"],
              ["ingress"], [f"{p}/alive/agent/*"]),
        _rule("agents-liveliness-receive", ["liveliness_token"], ["egress"],
              [f"{p}/alive/agent/*"]),
        _rule("world-publish", ["put"], ["ingress"],
              [f"{p}/robot/*/sense", f"{p}/world/poses", f"{p}/world/state", f"{p}/world/status"]),
        _rule("world-subscribe", ["declare_subscriber"], ["ingress"], [f"{p}/robot/*/cmd"]),
        _rule("world-receive", ["put"], ["egress"], [f"{p}/robot/*/cmd"]),
        _rule("world-token", ["liveliness_token"], ["ingress"], [f"{p}/alive/world/*"]),
        _rule("world-matching", ["declare_subscriber"], ["egress"],
              [f"{p}/robot/*/sense", f"{p}/world/poses", f"{p}/world/state", f"{p}/world/status",
               f"{p}/*/status"]),
        _rule("gate-publish", ["put"], ["ingress"], [f"{p}/robot/*/inbox", f"{p}/gate/status"]),
        _rule("gate-subscribe", ["declare_subscriber"], ["ingress"],
              [f"{p}/robot/*/tx", f"{p}/world/poses"]),
        _rule("gate-receive", ["put"], ["egress"], [f"{p}/robot/*/tx", f"{p}/world/poses"]),
        _rule("gate-token", ["liveliness_token"], ["ingress"], [f"{p}/alive/gate/*"]),
        _rule("gate-matching", ["declare_subscriber"], ["egress"],
              [f"{p}/robot/*/inbox", f"{p}/gate/status", f"{p}/*/status"]),
        _rule("robot-matching", ["declare_subscriber"], ["egress"],
              [f"{p}/robot/*/cmd", f"{p}/robot/*/tx", f"{p}/robot/*/status"]),
        _rule("claim-query", ["query"], ["ingress"], [f"{p}/claim"]),
        _rule("claim-reply", ["reply"], ["egress"], [f"{p}/claim"]),
        _rule("claim-matching", ["declare_queryable"], ["egress"], [f"{p}/claim"]),
    ]
    common = ["config-query", "config-reply", "config-matching", "ctl-subscribe", "ctl-receive"]
    policies = [
        {"id": "orchestrator", "rules": ["orchestrator-all"], "subjects": ["orchestrator"]},
        {"id": "world", "subjects": ["world"],
         "rules": common + ["agents-liveliness-watch", "agents-liveliness-receive",
                            "world-publish", "world-subscribe", "world-receive", "world-token",
                            "world-matching"]},
        {"id": "gate", "subjects": ["gate"],
         "rules": common + ["agents-liveliness-watch", "agents-liveliness-receive",
                            "gate-publish", "gate-subscribe", "gate-receive", "gate-token",
                            "gate-matching"]},
        {"id": "claim", "subjects": ["claim"],
         "rules": ["claim-query", "claim-reply", "claim-matching"]},
    ]
    for i in range(robots):
        r = f"{p}/robot/{i}"
        u = robot_user(i)
        rules += [
            _rule(f"{u}-publish", ["put"], ["ingress"], [f"{r}/cmd", f"{r}/tx", f"{r}/status"]),
            _rule(f"{u}-subscribe", ["declare_subscriber"], ["ingress"], [f"{r}/sense", f"{r}/inbox"]),
            _rule(f"{u}-receive", ["put"], ["egress"], [f"{r}/sense", f"{r}/inbox"]),
            _rule(f"{u}-token", ["liveliness_token"], ["ingress"], [f"{p}/alive/agent/{i}"]),
        ]
        policies.append({"id": u, "subjects": [u],
                         "rules": common + ["robot-matching", f"{u}-publish", f"{u}-subscribe",
                                            f"{u}-receive", f"{u}-token"]})
    subjects = [{"id": u, "usernames": [u]} for u in users(robots)]
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def router_config(robots: int = 100, run: str = "*", listen=("tcp/[::]:7447",),
                  dictionary: str = DICTIONARY, lease_ms: int = 1000) -> dict:
    """A zenohd (or orchestrator.deployment.router) config: router mode, no scouting,
    a 1 s lease like the emulator's processes, usrpwd and the ACL."""
    return {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {"tx": {"lease": lease_ms, "keep_alive": 4}},
            "auth": {"usrpwd": {"dictionary_file": dictionary}},
        },
        "access_control": acl(robots, run),
    }


def render(config: dict) -> str:
    """JSON (valid JSON5), one rule/subject/policy per line: small diffs."""
    head = {k: v for k, v in config.items() if k != "access_control"}
    a = config["access_control"]
    lines = ["// Generated by `python -m orchestrator.deployment.acl router-config`; do not edit by hand.",
             "// Zenoh router for a SubCDM run on a shared network: usrpwd + access control",
             "// (deploy/README.md, orchestrator/deployment/acl.py). Works with zenohd and orchestrator.deployment.router.",
             "{"]
    for k, v in head.items():
        lines.append(f"  {json.dumps(k)}: {json.dumps(v)},")
    lines.append('  "access_control": {')
    lines.append(f'    "enabled": {json.dumps(a["enabled"])},')
    lines.append(f'    "default_permission": {json.dumps(a["default_permission"])},')
    for section in ("rules", "subjects", "policies"):
        lines.append(f'    "{section}": [')
        lines += [f"      {json.dumps(item)}," for item in a[section]]
        lines.append("    ],")
    lines.append("  }")
    lines.append("}")
    return "\n".join(lines) + "\n"


def new_credentials(robots: int) -> dict:
    return {u: secrets.token_urlsafe(18) for u in users(robots)}


def write_dictionary(path, creds: dict, only=None):
    only = list(creds) if only is None else [u for u in creds if u in set(only)]
    data = "".join(f"{u}:{creds[u]}\n" for u in only)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(data)


def write_secrets(out_dir, robots: int) -> dict:
    """One file per holder (each ``user:password`` lines, mode 0600):
    router.txt (all: the router's dictionary), orchestrator.txt (its own and
    every robot's, to hand out to claiming robots), world.txt, gate.txt,
    claim.txt, robots.txt (every robot's, for hosts with fixed ids)."""
    os.makedirs(out_dir, exist_ok=True)
    creds = new_credentials(robots)
    robots_users = [robot_user(i) for i in range(robots)]
    files = {"router.txt": None, "orchestrator.txt": ["orchestrator"] + robots_users,
             "world.txt": ["world"], "gate.txt": ["gate"], "claim.txt": ["claim"],
             "robots.txt": robots_users}
    for name, only in files.items():
        write_dictionary(os.path.join(out_dir, name), creds, only)
    return creds


def _read(path) -> dict:
    out = {}
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            u, sep, pw = line.rstrip("\r\n").partition(":")
            if sep:
                out[u] = pw
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orchestrator.deployment.acl", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    rc = sub.add_parser("router-config", help="print the router's JSON5 config")
    rc.add_argument("--robots", type=int, default=100)
    rc.add_argument("--run", default="*", help="restrict to one run id (default: any)")
    rc.add_argument("--listen", action="append", help="default tcp/[::]:7447")
    rc.add_argument("--dictionary", default=DICTIONARY)
    rc.add_argument("--lease-ms", type=int, default=1000)
    sc = sub.add_parser("secrets", help="new random credentials, one file per holder")
    sc.add_argument("--robots", type=int, default=100)
    sc.add_argument("--out", required=True)
    ss = sub.add_parser("subset", help="print the lines of some users (a host's share)")
    ss.add_argument("dictionary")
    ss.add_argument("--ids", help="robot ids, e.g. 0-49")
    ss.add_argument("--users", nargs="*", default=[])
    args = ap.parse_args(argv)
    if args.cmd == "router-config":
        sys.stdout.write(render(router_config(args.robots, args.run,
                                              args.listen or ("tcp/[::]:7447",),
                                              args.dictionary, args.lease_ms)))
    elif args.cmd == "secrets":
        write_secrets(args.out, args.robots)
        print(f"credentials for {args.robots} robots written to {args.out}/ (mode 0600)",
              file=sys.stderr)
    else:
        from agent.identity import parse_ids
        creds = _read(args.dictionary)
        wanted = list(args.users) + ([robot_user(i) for i in parse_ids(args.ids)] if args.ids else [])
        missing = [u for u in wanted if u not in creds]
        if missing:
            print(f"not in {args.dictionary}: {', '.join(missing[:5])}", file=sys.stderr)
            return 1
        sys.stdout.write("".join(f"{u}:{creds[u]}\n" for u in wanted))
    return 0


if __name__ == "__main__":
    sys.exit(main())
