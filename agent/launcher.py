"""Several robot processes on one host: one OS process per robot, supervised.

    python -m subcdm.agent.launcher --connect tcp/10.0.0.5:7447 --run RUN --ids 0-49
    python -m subcdm.agent.launcher --connect tcp/10.0.0.5:7447 --run RUN --claim 25

``--ids`` takes ranges and lists (``0-9,20,30-34``; default $SUBCDM_ROBOT_IDS);
``--claim K`` starts K robots that each claim a free id from the orchestrator.
Each child is ``python -m subcdm.agent --run RUN --id ID`` with the launcher's Zenoh
flags; it dies with the launcher (PR_SET_PDEATHSIG). SIGTERM/SIGINT are passed
on to every child; a child still running 3 s later is killed. With
``--restart`` a robot that exits with an error is started again (a fresh
controller, as after a crash). The launcher exits when every child has: 0 if
all exited cleanly (a finished run), else 1.
"""
from __future__ import annotations

import argparse
import os
import secrets
import signal
import subprocess
import sys
import threading
import time

from subcdm.core.processes import set_on_signal
from subcdm.agent.identity import parse_ids
from subcdm.core.processes import die_with_parent, stop_all
from subcdm.core.zenoh_session import AGENT_ZENOH_RUNTIME, add_zenoh_flags




def child_argv(args, spec: str, life: int = 0) -> list:
    argv = [sys.executable, "-m", "subcdm.agent", "--run", args.run, "--id", spec,
            "--lease-ms", str(args.lease_ms), "--mode", args.mode]
    for e in args.connect:
        argv += ["--connect", e]
    for e in args.listen:
        argv += ["--listen", e]
    if args.zenoh_config:
        argv += ["--config", args.zenoh_config]
    if life:
        argv += ["--life", str(life)]
    return argv


class Launcher:
    def __init__(self, args, specs):
        self.args = args
        self.specs = specs             # one "--id" value per child
        self.procs = {}                # slot -> Popen
        self.lives = {}                # slot -> restarts so far
        self.codes = {}                # slot -> last exit code
        self.stop = threading.Event()
        self.env = dict(os.environ)
        self.env.setdefault("ZENOH_RUNTIME", AGENT_ZENOH_RUNTIME)
        self.env.pop("SUBCDM_CLAIM_NONCE", None)   # never one claimant for several slots
        self.env.pop("SUBCDM_CLAIM_NONCE_FILE", None)
        self.token = secrets.token_hex(16)   # slot nonces no other claimant can guess
        self.logs = []

    def log(self, text):
        print(f"subcdm.agent.launcher: {text}", file=sys.stderr, flush=True)

    def _out(self, slot):
        if not self.args.log_dir:
            return None
        os.makedirs(self.args.log_dir, exist_ok=True)
        name = self.specs[slot].replace(":", "_")
        fh = open(os.path.join(self.args.log_dir, f"agent_{name}_{slot}.log"), "ab")
        self.logs.append(fh)
        return fh

    def start(self, slot):
        life = self.lives.get(slot, 0)
        out = self._out(slot)
        env = self.env
        if self.specs[slot].startswith("claim"):
            # one claimant per slot: a restarted robot claims its own id again
            env = dict(env, SUBCDM_CLAIM_NONCE=f"{self.token}-{slot}")
        self.procs[slot] = subprocess.Popen(
            child_argv(self.args, self.specs[slot], life), stdin=subprocess.DEVNULL,
            stdout=out, stderr=subprocess.STDOUT if out else None, env=env,
            preexec_fn=die_with_parent, close_fds=True)

    def run(self) -> int:
        for slot in range(len(self.specs)):
            self.start(slot)
        self.log(f"started {len(self.specs)} robot process(es) for run {self.args.run}")
        restart_at = {}
        while self.procs:
            if self.stop.wait(0.2):
                break
            for slot, p in list(self.procs.items()):
                code = p.poll()
                if code is None:
                    continue
                del self.procs[slot]
                self.codes[slot] = code
                spec = self.specs[slot]
                if code != 0 and self.args.restart and self.lives.get(slot, 0) < self.args.max_restarts:
                    self.lives[slot] = self.lives.get(slot, 0) + 1
                    restart_at[slot] = time.monotonic() + 1.0
                    self.log(f"robot {spec} (pid {p.pid}) exited with code {code}; restarting")
                elif code != 0:
                    self.log(f"robot {spec} (pid {p.pid}) exited with code {code}")
            for slot, t in list(restart_at.items()):
                if time.monotonic() >= t and not self.stop.is_set():
                    del restart_at[slot]
                    self.start(slot)
        self.shutdown()
        bad = {self.specs[s]: c for s, c in self.codes.items() if c != 0}
        if bad:
            self.log(f"{len(bad)} robot process(es) ended with an error: {bad}")
        return 1 if bad else 0

    def shutdown(self, grace_s: float = 3.0):
        stop_all(self.procs.values(), grace_s)
        for s, p in self.procs.items():
            # stopped by us (or by the same Ctrl-C): a clean end, whatever the
            # signal did to the code
            clean = (0, -signal.SIGTERM, -signal.SIGINT)
            self.codes.setdefault(s, 0 if p.returncode in clean else p.returncode)
        self.procs = {}
        for fh in self.logs:
            fh.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m subcdm.agent.launcher", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_zenoh_flags(ap)
    ap.add_argument("--run", default=os.environ.get("SUBCDM_RUN"), help="run id ($SUBCDM_RUN)")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--ids", default=os.environ.get("SUBCDM_ROBOT_IDS"),
                       help="robot ids, e.g. 0-49 or 0-9,20 ($SUBCDM_ROBOT_IDS)")
    group.add_argument("--claim", type=int, metavar="K",
                       help="start K robots that claim free ids from the orchestrator")
    ap.add_argument("--lease-ms", type=int, default=1000)
    ap.add_argument("--restart", action="store_true", help="restart a robot that fails")
    ap.add_argument("--max-restarts", type=int, default=5)
    ap.add_argument("--log-dir", help="one log file per robot process")
    args = ap.parse_args(argv)
    if not args.run:
        ap.error("--run (or SUBCDM_RUN) is required")
    try:
        if args.claim is not None:
            if args.claim < 1:
                raise ValueError("--claim needs K >= 1")
            specs = ["claim"] * args.claim
        elif args.ids:
            specs = [str(i) for i in parse_ids(args.ids)]
        else:
            raise ValueError("give --ids (or SUBCDM_ROBOT_IDS) or --claim K")
    except ValueError as exc:
        ap.error(str(exc))
    launcher = Launcher(args, specs)
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, set_on_signal(launcher.stop))
    return launcher.run()


if __name__ == "__main__":
    sys.exit(main())
