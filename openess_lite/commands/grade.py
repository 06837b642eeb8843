"""``openess grade``: grade submitted assignment notebooks, one report each (submissions are only read).

The work is :func:`openess_lite.grade.grade_notebook`; this grades every submission given, goes
on past one that cannot be graded, prints each report and optionally writes them all to JSON.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..grade import DEFAULT_TIMEOUT_S, grade_notebook
from .guards import add_force_option, guard_outputs


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("submissions", nargs="+", type=Path, metavar="SUBMISSION.ipynb",
                        help="filled-in student notebook(s); they are only read")
    parser.add_argument("--solution", type=Path, default=None,
                        help="the solution notebook (default: looked up in --solutions)")
    parser.add_argument("--solutions", type=Path, default=None,
                        help="folder of solution notebooks, e.g. DIR/solutions from `openess assignments` "
                             "(default: the kit's notebooks/)")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S,
                        help=f"time limit per cell, seconds (default {DEFAULT_TIMEOUT_S})")
    parser.add_argument("--cwd", type=Path, default=None,
                        help="kernel working directory (default: the solution notebook's folder)")
    parser.add_argument("--json", type=Path, default=None,
                        help="also write every report to this JSON file")
    parser.add_argument("--executed", type=Path, default=None,
                        help="folder to write each graded notebook, with its outputs, into")
    add_force_option(parser)   # writing into the kit's data/ folder needs it


def main(args) -> int:
    """Grade every submission; one that cannot be graded is reported and the rest go on.

    Returns 0 when every submission was graded (whatever the scores), 1 otherwise.
    """
    guard_outputs("grade", args)   # before any work: nothing bundled or foreign is overwritten
    reports, failed = [], 0
    for submission in args.submissions:
        executed = None
        if args.executed is not None:
            args.executed.mkdir(parents=True, exist_ok=True)
            executed = args.executed / f"{submission.stem}.graded.ipynb"
        try:
            report = grade_notebook(submission, args.solution, solution_dir=args.solutions,
                                    timeout_s=args.timeout, cwd=args.cwd, executed_out=executed)
        except (FileNotFoundError, ValueError) as err:
            print(f"cannot grade {submission}: {err}\n", file=sys.stderr)
            reports.append({"submission": str(submission), "error": str(err)})
            failed += 1
            continue
        print(report.table())
        print()
        sys.stdout.flush()
        reports.append(report.to_dict())
    if args.json is not None:
        args.json.write_text(json.dumps(reports, indent=2) + "\n")
    return 1 if failed else 0
