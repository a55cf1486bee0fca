"""The ``coopmcl`` command: one subcommand per job.

Each job module offers ``add_parser(subparsers)``, which registers its subcommand and sets
``run`` (a function of the parsed arguments returning the exit code).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from train import (
    bench,
    benchmark,
    calibrate_points,
    convert_log,
    demo,
    evaluate,
    learning_curves,
    replay_log,
    reproduce,
    study,
    train_ppo,
)
from train.jobs import WorkerDiedError

JOBS = (
    reproduce, study, evaluate, benchmark, train_ppo, learning_curves, demo, calibrate_points, replay_log, convert_log,
    bench,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="coopmcl",
        description="Cooperative Monte Carlo Localization with environmental cameras (Liang et al. 2010).",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for job in JOBS:
        job.add_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except WorkerDiedError as exc:
        print(f"coopmcl {args.command}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
