"""A pre-loaded robot-process factory: one OS process per robot, by fork.

Starting a robot with ``python -m subcdm.agent`` costs ~0.1 s of CPU, mostly imports;
100 of them need ~10 CPU-seconds, more than the 5 s start-up budget on two
cores. This process imports the robot's code once and then forks a fresh
process per robot on request, before any Zenoh session exists (the import
starts no thread, so the fork is safe). Each child is then an ordinary robot
process: its own PID, its own Zenoh session, nothing shared at run time.

Protocol on stdin/stdout, one line each:
  ``{"spawn": NAME, "log": LOGFILE or "-", "argv": [...], "env": {...}}`` (JSON)
  -> ``pid NAME PID``; later ``exit PID CODE``. ``env`` is added to the
  child's environment (its credentials: a pipe, never its command line).
The zygote and its children die with their parent (PR_SET_PDEATHSIG).
Its own arguments (``--run RUN``) only label its command line, which the
children inherit, so a run's robots can be found in the process table.
"""
from __future__ import annotations

import json
import os
import select
import signal
import sys

import subcdm.agent.node as agent_node  # pre-loaded for the children
from subcdm.core import strategies
from subcdm.core.processes import die_with_parent

strategies.registered()   # the entry points read once, not in every child




def _child(log: str, argv: list, env: dict, fds: tuple):
    os.setsid()                      # no terminal signals: the orchestrator stops us
    die_with_parent()
    # The log and /dev/null first, then onto 0, 1 and 2 (which replaces the
    # zygote's pipes there). Closing the pipes first had let the log take fd 0,
    # where /dev/null (read-only) then replaced it: every robot's output was
    # lost and a print failed (exit code 120 at the final flush).
    out = os.open(os.devnull if log == "-" else log, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(out, 1)
    os.dup2(out, 2)
    for fd in {out, null, *fds} - {0, 1, 2}:
        os.close(fd)
    sys.stdin = open(0)
    sys.stdout = open(1, "w", buffering=1)
    sys.stderr = open(2, "w", buffering=1)
    signal.signal(signal.SIGCHLD, signal.SIG_DFL)
    os.environ.update(env)
    code = 1
    try:
        code = agent_node.main(argv) or 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:
        import traceback
        traceback.print_exc()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def main() -> int:
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    stdin, stdout = sys.stdin.fileno(), sys.stdout.fileno()
    buf = b""
    children = set()
    while True:
        ready, _, _ = select.select([stdin], [], [], 0.05)
        while children:                       # reap, single-threaded
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            children.discard(pid)
            os.write(stdout, f"exit {pid} {os.waitstatus_to_exitcode(status)}\n".encode())
        if not ready:
            continue
        data = os.read(stdin, 65536)
        if not data:
            break                            # parent closed the pipe: done
        buf += data
        while b"\n" in buf:
            line, buf = buf.split(b"\n", 1)
            try:
                req = json.loads(line)
                name, log, argv = req["spawn"], req["log"], list(req["argv"])
                env = {str(k): str(v) for k, v in (req.get("env") or {}).items()}
            except (ValueError, KeyError, TypeError):
                continue
            pid = os.fork()
            if pid == 0:
                _child(log, argv, env, (stdin, stdout))
            children.add(pid)
            os.write(stdout, f"pid {name} {pid}\n".encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
