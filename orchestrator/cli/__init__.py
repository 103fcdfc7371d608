"""``subcdm``: the orchestrator's command line (one module per subcommand:
flags in, plain values out to library code that never sees argparse)."""
from __future__ import annotations

import argparse
import os
import signal
import sys

from subcdm.core.config import ConfigError
# the names scripts and tests import from here
from subcdm.orchestrator.cli.run_flags import (add_run_flags, config_from_args,  # noqa: F401
                                        make_out_dir, print_summary, progress_line)


def cmd_scenarios(args) -> int:
    from subcdm.orchestrator.experiments.scenarios import builtin
    for name, (path, text) in builtin().items():
        print(f"{name:16s} {text}")
    return 0


DESCRIPTION = """\
SubCDM swarm emulator: collective decision-making (which floor colour dominates)
by a swarm of foot-bot-like robots, with the SubCDM subset strategies (leader,
distributed) or the whole swarm running DMVD. `run` starts every robot as its
own OS process over Zenoh; `simulate` runs the same controllers in one process;
`sweep` and `report` run the paper's experiments and check its claims;
`view` opens a recording, natively or in a browser.
Each run writes results/<run>.json and a Rerun recording results/<run>.rrd."""

EXAMPLES = """\
examples:
  subcdm run --strategy distributed --black 0.44          # 100 robot processes
  subcdm view results/distributed-b0.44-n100-s7-emulator.rrd        # watch the recording
  subcdm view results/distributed-b0.44-n100-s7-emulator.rrd --web  # ... in a browser
  subcdm run --strategy leader --scenario faulty-robots    # a robustness scenario
  subcdm simulate --strategy swarm --black 0.46 --seed 3   # in-process, fast
  # default names: strategy-bBLACK-nROBOTS-sSEED[-SCENARIO]-ENGINE
  subcdm sweep sweeps/paper-ratio.toml --reps 20 --out results/ratio.jsonl
  subcdm report results/ratio.jsonl --out report/
each subcommand: subcdm COMMAND --help"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="subcdm", description=DESCRIPTION, epilog=EXAMPLES,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    from subcdm.orchestrator.cli import report, run, simulate, sweep, view
    simulate.register(sub)
    sc = sub.add_parser("scenarios", help="list the built-in robustness scenarios",
                        description="The built-in robustness scenarios (use one with "
                                    "--scenario NAME on run, simulate and sweep).",
                        epilog="example: subcdm scenarios; subcdm simulate --scenario noise-20")
    sc.set_defaults(func=cmd_scenarios)
    sweep.register(sub)
    report.register(sub)
    run.register(sub)
    view.register(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    code = _dispatch(args)
    if argv is None:
        # The program itself, its work done and written: a Ctrl-C or SIGTERM
        # from here (a second press, say) ends it at once with the code it
        # has, not by a KeyboardInterrupt in the interpreter's teardown
        # (measured: exit -2 instead of 130 after `simulate` wrote its result)
        def done(*_):
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
        signal.signal(signal.SIGINT, done)
        signal.signal(signal.SIGTERM, done)
    if argv is None and args.command in ("run", "simulate"):
        # The program itself (not a caller of main): the result is written, the
        # recording flushed and closed and every child reaped, so skip the
        # interpreter's teardown of Zenoh, Rerun and pyarrow, which took
        # 0.5-0.9 s of the 3 s stop budget on a loaded machine (measured at 100
        # robots), and in which a second Ctrl-C found SIGINT reset to its
        # default and killed `simulate` (exit -2 instead of 130, 5 of 5).
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def _dispatch(args) -> int:
    try:
        return args.func(args)
    except ConfigError as exc:
        from subcdm.orchestrator.observing.results import OutputError
        kind = "" if isinstance(exc, OutputError) else "config error: "
        print(f"subcdm: {kind}{exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:      # Ctrl-C before a run's own handlers were up
        print("subcdm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
