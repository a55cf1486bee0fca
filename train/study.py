"""``coopmcl study <name>``: studies that map where a result of the paper holds, each a job like
``reproduce`` (a table, ``--json PATH``, figures, every run in a JSONL)."""

from __future__ import annotations

import argparse

from train import negative_information

STUDIES = (negative_information,)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("study", help="studies mapping the conditions of the paper's results")
    studies = parser.add_subparsers(dest="study", required=True, metavar="STUDY")
    for module in STUDIES:
        module.add_parser(studies)
