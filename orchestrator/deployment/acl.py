"""Zenoh access control for a run: the router config of deploy/zenoh/router.json5
(and of the embedded router) and the credentials that go with it.

Every process authenticates with Zenoh user/password (usrpwd); the router's
ACL (default deny) lets each user do only what its role needs. The rules are
built from the key table of core/protocol.py (``KEYS``: each key's publisher
and subscribers), so they follow the wire contract by construction:

| user          | may publish (put)                           | may receive (subscribe)              |
|---------------|---------------------------------------------|--------------------------------------|
| orchestrator  | ctl, event; serves config and claim         | world/state, */status, robot/*/status; all liveliness |
| world         | world/frame, world/state, world/status      | gate/commands, ctl                   |
| gate          | robot/*/in, gate/commands, gate/status      | robot/*/out, world/frame, ctl; agents' liveliness |
| robot-<i>     | robot/<i>/out, robot/<i>/status             | robot/<i>/in, ctl                    |
| claim         | nothing; may only query ``claim``           | the claim reply                      |
| recorder      | nothing                                     | everything of the run (read-only)    |

plus: world, gate and robots query ``config``; each declares only its own
liveliness token (``alive/<kind>/<id>``). A robot's rules name its own id,
so robot k can neither publish on robot j's keys nor hear robot j's input;
a put on a wildcard key (``robot/*/out``) is not included in any robot's
rule and is refused.

Matching is by key-expression inclusion, and under default deny even the
router's *egress* declarations need allowing: a Zenoh client sends a put only
when it knows of a matching subscriber, so each publisher is told of the
subscriptions on what its role publishes (the ``*-matching`` rules); without
them its first messages got through and later ones were dropped at the source
(measured). A new subscriber (e.g. a recorder on ``subcdm/**``) needs its own
user and rules.

    python -m subcdm.orchestrator.deployment.acl router-config --robots 100 > deploy/zenoh/router.json5
    python -m subcdm.orchestrator.deployment.acl secrets --robots 100 --out deploy/secrets
    python -m subcdm.orchestrator.deployment.acl subset deploy/secrets/router.txt --ids 0-49 > host-a.txt
"""
from __future__ import annotations

import argparse
import json
import os
import secrets
import sys

from subcdm.core import protocol as P
from subcdm.core.zenoh_session import robot_user

MESSAGES = ("put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
            "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")
# recorder: a read-only user (a remote Rerun recorder, a test's witness): it
# may receive everything of the run and publish nothing
ROLE_USERS = ("orchestrator", "world", "gate", "claim", "recorder")
DICTIONARY = "/etc/zenoh/credentials.txt"   # where the router image reads its dictionary


def users(robots: int) -> list:
    return list(ROLE_USERS) + [robot_user(i) for i in range(robots)]


def _rule(rid, messages, flows, keys):
    return {"id": rid, "messages": list(messages), "flows": list(flows),
            "permission": "allow", "key_exprs": list(keys)}


QUERYABLES = ("config", "claim")     # the keys of P.KEYS served by a queryable
# who watches whose liveliness tokens (alive/<kind>/<id>)
WATCHES = {"gate": ("agent",), "orchestrator": ("*",), "recorder": ("*",)}


def _users_of(role: str, robots: int) -> list:
    """The users that play a role of P.KEYS (agent: one per robot)."""
    return [robot_user(i) for i in range(robots)] if role == "agent" else [role]


def _expand(key: str, user: str) -> str:
    """A key of P.KEYS for one user: a robot's own id, or any robot's (*)."""
    if "<id>" not in key:
        return key
    return key.replace("<id>", user.split("-", 1)[1] if user.startswith("robot-") else "*")


def acl(robots: int, run: str = "*") -> dict:
    """The ``access_control`` section for robots 0..robots-1 (run ``run``, or any)."""
    p = f"subcdm/{run}"
    grants = {}      # user -> {(messages, flow): set of key expressions}

    def allow(user, messages, flow, key):
        grants.setdefault(user, {}).setdefault((tuple(messages), flow), set()).add(f"{p}/{key}")

    for key, (publisher, subscribers) in P.KEYS.items():
        for pub in _users_of(publisher, robots):
            k = _expand(key, pub)
            if key in QUERYABLES:
                allow(pub, ["declare_queryable", "reply"], "ingress", k)
                allow(pub, ["query"], "egress", k)
            else:
                allow(pub, ["put"], "ingress", k)
                # matching: the subscribers' declarations reach the publisher;
                # the gate subscribes robot/*/out, which robot/<i>/out does not include
                allow(pub, ["declare_subscriber"], "egress", _expand(key, "any"))
        for role in subscribers:
            for sub in _users_of(role, robots):
                k = _expand(key, sub)
                if key in QUERYABLES:
                    allow(sub, ["query"], "ingress", k)
                    allow(sub, ["reply", "declare_queryable"], "egress", k)
                else:
                    allow(sub, ["declare_subscriber"], "ingress", k)
                    allow(sub, ["put"], "egress", k)
    for role in ("world", "gate", "agent", "orchestrator"):
        for user in _users_of(role, robots):
            ident = user.split("-", 1)[1] if user.startswith("robot-") else "*"
            allow(user, ["liveliness_token"], "ingress", f"alive/{role}/{ident}")
    for watcher, kinds in WATCHES.items():
        for kind in kinds:
            allow(watcher, ["declare_liveliness_subscriber", "liveliness_query"], "ingress",
                  f"alive/{kind}/*")
            allow(watcher, ["liveliness_token"], "egress", f"alive/{kind}/*")
    allow("recorder", ["declare_subscriber"], "ingress", "**")
    allow("recorder", ["put"], "egress", "**")
    rules, policies = [], []
    for user in users(robots):
        ids = []
        for n, ((messages, flow), keys) in enumerate(sorted(grants.get(user, {}).items())):
            rid = f"{user}-{n}"
            rules.append(_rule(rid, messages, (flow,), sorted(keys)))
            ids.append(rid)
        policies.append({"id": user, "subjects": [user], "rules": ids})
    subjects = [{"id": u, "usernames": [u]} for u in users(robots)]
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def router_config(robots: int = 100, run: str = "*", listen=("tcp/[::]:7447",),
                  dictionary: str = DICTIONARY, lease_ms: int = 1000) -> dict:
    """A zenohd (or subcdm.orchestrator.deployment.router) config: router mode, no scouting,
    a 1 s lease like the emulator's processes, the session limits of
    subcdm.core.zenoh_session.router_limits (Zenoh's default admits 1000), usrpwd and the ACL."""
    from subcdm.core.zenoh_session import router_limits
    return {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "unicast": router_limits(),
            "link": {"tx": {"lease": lease_ms, "keep_alive": 4}},
            "auth": {"usrpwd": {"dictionary_file": dictionary}},
        },
        "access_control": acl(robots, run),
    }


def render(config: dict) -> str:
    """JSON (valid JSON5), one rule/subject/policy per line: small diffs."""
    head = {k: v for k, v in config.items() if k != "access_control"}
    a = config["access_control"]
    lines = ["// Generated by `python -m subcdm.orchestrator.deployment.acl router-config`; do not edit by hand.",
             "// Zenoh router for a SubCDM run on a shared network: usrpwd + access control",
             "// (deploy/README.md, orchestrator/deployment/acl.py). Works with zenohd and subcdm.orchestrator.deployment.router.",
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
             "recorder.txt": ["recorder"],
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
    ap = argparse.ArgumentParser(prog="python -m subcdm.orchestrator.deployment.acl", description=__doc__,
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
        from subcdm.agent.identity import parse_ids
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
