"""What the long command-line jobs (``evaluate``, ``reproduce``) share: an output folder checked
before the work starts, a progress bar, and tasks run here or in spawned processes with each
result handed over as it finishes, so that Ctrl-C keeps the finished ones."""

from __future__ import annotations

import multiprocessing
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, TypeVar

Task = TypeVar("Task")
Result = TypeVar("Result")


def writable_dir(path: str | Path, option: str) -> Path:
    """``path`` as a folder, created if need be; ``SystemExit`` naming ``option`` when it cannot
    be written (found before hours of work, not after)."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise SystemExit(f"{option} {path}: cannot write there ({exc.strerror or exc})") from exc
    return out


def progress_bar(total: int, desc: str, unit: str) -> Any:
    """A tqdm bar on stderr, or None without tqdm."""
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return None
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr)


def run_tasks(
    function: Callable[[Task], Result], tasks: Sequence[Task], jobs: int, keep: Callable[[Result], None]
) -> bool:
    """``function`` on every task, here when ``jobs`` is 1, else in ``jobs`` spawned processes;
    ``keep`` receives each result as it finishes. Returns whether Ctrl-C stopped the run (the
    tasks not started are cancelled; what ``keep`` received stands)."""
    try:
        if jobs == 1:
            for task in tasks:
                keep(function(task))
        else:
            context = multiprocessing.get_context("spawn")  # numba's threads do not survive fork
            with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
                futures = [pool.submit(function, task) for task in tasks]
                try:
                    for future in as_completed(futures):
                        keep(future.result())
                except KeyboardInterrupt:
                    for future in futures:
                        future.cancel()
                    raise
    except KeyboardInterrupt:
        return True
    return False
