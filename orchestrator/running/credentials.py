"""Per-run credentials and access control for the emulator's own router.

The embedded router (in the orchestrator or the range-gate process) starts
with Zenoh user/password authentication and the run's ACL
(orchestrator/deployment/acl.py, built from the key table of core/protocol.py):
robot k may publish only its own keys and hear only its own input, only the
world publishes frames and state, only the gate the robots' inputs and its
commands, only the orchestrator ctl, event and the config.

Every user of the run gets a fresh random password. They reach the child
processes in their environment only (``SUBCDM_PASSWORD``; /proc/PID/environ
is readable by the same user alone, unlike the command line), and the
router's dictionary is a 0600 file in a private 0700 directory that is
removed when the run ends.
"""
from __future__ import annotations

import json
import os
import secrets
import shutil
import tempfile

from subcdm.orchestrator.deployment import acl


class RunCredentials:
    def __init__(self, run_id: str, robots: int):
        self.run_id, self.robots = run_id, robots
        self.passwords = {u: secrets.token_urlsafe(18) for u in acl.users(robots)}
        self.dir = tempfile.mkdtemp(prefix=f"subcdm-{run_id}-")   # mode 0700
        self.dictionary = os.path.join(self.dir, "dictionary.txt")
        acl.write_dictionary(self.dictionary, self.passwords)         # mode 0600

    def password(self, user: str) -> str:
        return self.passwords[user]

    def env_for(self, user, base: dict) -> dict:
        """``base`` with this user's password (None: none) and no other credentials."""
        env = {k: v for k, v in base.items()
               if k not in ("SUBCDM_CREDENTIALS", "SUBCDM_PASSWORD", "SUBCDM_USER")}
        if user is not None:
            env["SUBCDM_PASSWORD"] = self.passwords[user]
        return env

    def access_control(self) -> dict:
        return acl.acl(self.robots, self.run_id)

    def router_config_file(self, listen: str, lease_ms: int) -> str:
        """A router config (JSON5) for a router hosted by a child process:
        listen endpoint, usrpwd dictionary, the run's ACL; mode 0600."""
        conf = acl.router_config(self.robots, self.run_id, listen=(listen,),
                                 dictionary=self.dictionary, lease_ms=lease_ms)
        path = os.path.join(self.dir, "router.json5")
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as fh:
            json.dump(conf, fh)
        return path

    def remove(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def child_env(credentials, external_router: bool, user, base=None) -> dict:
    """A child process's environment (``base``: default ours): with the run's
    ``credentials``, its own password only (``user`` None: no password at
    all); with an external router, the caller's credentials (each child
    finds its own line); with an unauthenticated embedded router, none: it
    refuses a client that presents a user/password (zenoh 1.10)."""
    base = dict(os.environ if base is None else base)
    if credentials is not None:
        return credentials.env_for(user, base)
    if not external_router:
        for name in ("SUBCDM_CREDENTIALS", "SUBCDM_PASSWORD"):
            base.pop(name, None)
    return base
