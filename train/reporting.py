"""Tables and JSON for the command-line jobs: every job that reports figures prints a table and,
with ``--json``, the same figures as one JSON object (to stdout, or to a file given as
``--json PATH``)."""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from filters.json_values import strict_json as strict_json  # the reports' JSON values, re-exported


def add_json_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--json",
        nargs="?",
        const="-",
        default=None,
        metavar="PATH",
        help="also write the figures as one JSON object: to stdout (instead of the table) or to PATH",
    )


def machine_info() -> dict[str, Any]:
    """What the figures were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import numpy

    info: dict[str, Any] = {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "platform": platform.platform(),
    }
    try:
        import numba

        info["numba"] = numba.__version__
    except ImportError:  # pragma: no cover - numba is a dependency
        pass
    return info


def format_table(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> str:
    """A plain-text table; floats shown with 4 significant digits."""

    def cell(value: Any) -> str:
        if isinstance(value, float):
            return f"{value:,.4g}" if abs(value) < 1e6 else f"{value:,.0f}"
        return "" if value is None else str(value)

    body = [[cell(row.get(col)) for col in columns] for row in rows]
    widths = [max(len(col), *(len(r[i]) for r in body)) if body else len(col) for i, col in enumerate(columns)]
    lines = ["  ".join(col.ljust(w) for col, w in zip(columns, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in body]
    return "\n".join(lines)


def emit(report: dict[str, Any], table: str, json_target: str | None) -> None:
    """Print ``table`` (unless JSON goes to stdout) and write ``report`` as JSON where asked."""
    if json_target == "-":
        json.dump(strict_json(report), sys.stdout, indent=2, allow_nan=False)
        sys.stdout.write("\n")
        return
    print(table)
    if json_target:
        path = Path(json_target)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(strict_json(report), indent=2, allow_nan=False) + "\n")
        except OSError as exc:
            raise SystemExit(f"--json {json_target}: cannot write ({exc.strerror})") from exc
        print(f"figures written to {path}")
