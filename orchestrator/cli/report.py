"""``subcdm report``: the paper's figures, a markdown table and fidelity.md from
sweep results (orchestrator/reports/report.py, figures.py, fidelity.py)."""
from __future__ import annotations

import argparse

from subcdm.orchestrator.reports.report import FIGURES, write_report


def cmd_report(args) -> int:
    import sys
    try:
        only = [f.strip().removesuffix(".png") for f in args.figures.split(",")] if args.figures else None
        summary = write_report(args.results, args.out, only)
    except (FileNotFoundError, ValueError) as exc:
        print(f"subcdm report: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:             # --out a file, a read-only place, a full disk
        print(f"subcdm report: {exc.filename or args.out}: {exc.strerror}", file=sys.stderr)
        return 2
    if args.readme:
        from subcdm.orchestrator.reports.fidelity import embed_in_readme
        try:
            with open(summary["fidelity"], encoding="utf-8") as fh:
                embed_in_readme(args.readme, fh.read())
        except (OSError, ValueError) as exc:
            print(f"subcdm report: --readme: {exc}", file=sys.stderr)
            return 2
        print(f"{args.readme}: fidelity table replaced")
    for f in summary["figures"]:
        print(f)
    print(summary["markdown"])
    print(summary["fidelity"])
    return 0


def register(sub):
    p = sub.add_parser(
        "report", help="the paper's figures (PNG) and a markdown table from sweep results",
        description="The paper's figures (PNG), report.md and fidelity.md (each of the paper's "
                    "claims, baseline and robustness, with the measured figure and a verdict) "
                    "from the rows of one or more sweep stores.",
        epilog="examples:\n  subcdm report results/ratio.jsonl --out report/\n"
               "  subcdm report docs/sweep/*.jsonl.gz --out docs/sweep/paper --readme README.md",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", nargs="+", help="results JSONL file(s) written by `subcdm sweep`")
    p.add_argument("--out", default="report", help="output directory (default: report/)")
    p.add_argument("--figures", help=f"only these figures, comma separated: {', '.join(FIGURES)}")
    p.add_argument("--readme", metavar="FILE",
                   help="also put fidelity.md's claims table into FILE, between its fidelity markers")
    p.set_defaults(func=cmd_report)
