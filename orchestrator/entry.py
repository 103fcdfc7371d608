"""The ``subcdm`` program's entry point (pyproject's ``[project.scripts]`` and
``python -m subcdm``). It takes SIGINT and SIGTERM before anything else
is imported: the CLI's imports (numpy, zenoh, rerun, ...) take 0.3-2 s, and a
SIGTERM in them used to kill the program by its default action (exit -15)
and a Ctrl-C ended it in a KeyboardInterrupt traceback. This module imports
only ``signal``, ``os`` and ``sys``, so its handlers are up as soon as the
interpreter runs the program's first line.

Both signals raise KeyboardInterrupt until a command puts up its own
handlers (``run``, ``simulate``, ``sweep`` and ``view`` do before they start
anything): the CLI ends it as ``subcdm: interrupted``, exit 130, and the
files a command was claiming in --out are let go on the way out."""
import os
import signal
import sys


_in_main = False


def _interrupted() -> None:
    print("subcdm: interrupted", file=sys.stderr)
    sys.stderr.flush()
    os._exit(130)               # not the interpreter's teardown (a second signal there)


def _interrupt(signum, frame):
    if not _in_main:            # the console script's own lines, before main()'s try
        _interrupted()
    raise KeyboardInterrupt


# at import: the console script imports this module, then calls main()
signal.signal(signal.SIGINT, _interrupt)
signal.signal(signal.SIGTERM, _interrupt)


def main() -> int:
    global _in_main
    try:
        _in_main = True
        from subcdm.orchestrator.cli import main as cli_main
        return cli_main()
    except KeyboardInterrupt:       # in the imports or the parsing: nothing started
        _interrupted()
