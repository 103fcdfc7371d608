"""``subcdm``: the orchestrator's command line.

One module per subcommand (simulate, run, sweep, report) turns its flags into
plain values (a Config, recording options, a sweep spec) and calls library
code that never sees argparse and leaves the environment alone.
"""
from __future__ import annotations

import argparse
import os
import sys

from core.config import ConfigError
# the names scripts and tests import from here
from orchestrator.cli.run_flags import (add_run_flags, config_from_args,  # noqa: F401
                                        make_out_dir, print_summary, progress_line)


def cmd_scenarios(args) -> int:
    from orchestrator.experiments.scenarios import builtin
    for name, (path, text) in builtin().items():
        print(f"{name:16s} {text}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="subcdm", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    from orchestrator.cli import report, run, simulate, sweep
    simulate.register(sub)
    sc = sub.add_parser("scenarios", help="list the built-in robustness scenarios")
    sc.set_defaults(func=cmd_scenarios)
    sweep.register(sub)
    report.register(sub)
    run.register(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code = args.func(args)
    except ConfigError as exc:
        print(f"subcdm: config error: {exc}", file=sys.stderr)
        return 2
    if argv is None and args.command == "run":
        # The program itself (not a caller of main): the result is written and
        # every child reaped, so skip the interpreter's teardown of Zenoh,
        # Rerun and pyarrow, which took 0.5-0.9 s of the 3 s stop budget on a
        # loaded machine (measured at 100 robots).
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
