"""``coopmcl convert-log LOG BAG``: a CARMEN log (e.g. the Intel Research Lab's) written as a ROS 2
bag, sqlite3 or MCAP storage, that ``coopmcl replay-log BAG`` replays (:mod:`filters.logs.rosbag`):
the scans on ``/scan``, the odometry on ``/odom`` (or ``/tf``), the corrected poses on
``/ground_truth``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from filters.logs.carmen import CarmenLogError
from filters.logs.rosbag import STORAGES, BagTopics, write_carmen_bag


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "convert-log", help="write a CARMEN log as a ROS 2 bag (sqlite3 or MCAP)", description=__doc__
    )
    parser.add_argument("log", type=Path, metavar="LOG", help="CARMEN log (plain or .gz)")
    parser.add_argument("bag", type=Path, metavar="BAG", help="the bag folder to create (must not exist)")
    parser.add_argument("--storage", choices=STORAGES, default="sqlite3", help="rosbag2 storage (default sqlite3)")
    parser.add_argument("--tf", action="store_true", help="odometry as /tf odom → base_link instead of /odom")
    parser.add_argument("--max-scans", type=int, default=None, metavar="N", help="stop after N scans")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.bag.exists():
        raise SystemExit(f"convert-log: {args.bag} exists already (a bag is written into a new folder)")
    if args.max_scans is not None and args.max_scans < 1:
        raise SystemExit(f"convert-log: --max-scans must be >= 1, got {args.max_scans}")
    topics = BagTopics(odometry="/tf") if args.tf else BagTopics()
    try:
        counts = write_carmen_bag(args.log, args.bag, args.storage, topics, args.tf, args.max_scans)
    except (CarmenLogError, FileNotFoundError) as exc:
        raise SystemExit(f"convert-log: {exc}") from exc
    print(json.dumps({"bag": str(args.bag), "storage": args.storage, "messages": counts}, indent=2))
    return 0
