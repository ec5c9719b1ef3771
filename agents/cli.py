"""The ``newtonpf`` command line.

Subcommands:

* ``reproduce``: the paper's Test 1 and Test 2 (``agents.reproduction``).

Later issues add ``eval``, ``train`` and ``compare``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path


def _reproduce(args: argparse.Namespace) -> int:
    from agents.reproduction.run import reproduce

    outcome = reproduce(args.out, make_figures=not args.no_figures, sensitivity=args.sensitivity, show_progress=not args.quiet)
    print(f"report: {outcome['report']}")
    print(f"results: {outcome['results']}")
    for criterion, holds, evidence in outcome["acceptance"]:
        print(f"  [{'ok' if holds else 'FAIL'}] {criterion}: {evidence}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``newtonpf``."""
    parser = argparse.ArgumentParser(prog="newtonpf", description="Newton potential-field control: experiments and benchmarks.")
    commands = parser.add_subparsers(dest="command", required=True)
    reproduce = commands.add_parser(
        "reproduce",
        help="reproduce the paper's Test 1 and Test 2",
        description="Run Test 1 and Test 2 of Safeea et al. (2020); write report.md, results.json and PNG figures.",
    )
    reproduce.add_argument("--out", type=Path, default=Path("reproduction"), help="output folder (default: ./reproduction)")
    reproduce.add_argument("--no-figures", action="store_true", help="skip the figures")
    reproduce.add_argument(
        "--sensitivity", action="store_true", help="also run Test 2 over a grid of the parameters the paper leaves open (slow)"
    )
    reproduce.add_argument("--quiet", action="store_true", help="no progress bar")
    reproduce.set_defaults(handler=_reproduce)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``newtonpf`` console script."""
    args = build_parser().parse_args(argv)
    return int(args.handler(args))


if __name__ == "__main__":
    sys.exit(main())
