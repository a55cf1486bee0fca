"""What the long command-line jobs (``evaluate``, ``reproduce``, the studies) share: an output
folder checked before the work starts, a progress bar, and tasks run here or in spawned processes
with each result handed over as it finishes (and logged as a JSON line), so that Ctrl-C — or a
worker process that dies — keeps the finished ones."""

from __future__ import annotations

import json
import multiprocessing
import signal
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, Generic, TypeVar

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


class WorkerDiedError(RuntimeError):
    """A worker process died under a job (killed, out of memory); the message names it. What the
    job received before stands."""


def describe_exit(exitcode: int | None) -> str:
    """How a process ended, from its ``exitcode`` (negative: the signal that killed it)."""
    if exitcode is None:
        return "is gone"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "an unknown signal"
        return f"was killed by signal {-exitcode} ({name})"
    return f"exited with code {exitcode}"


def _dead_workers(workers: dict[int, Any]) -> str:
    """The workers of a broken pool that died first: the pool itself stops the others with
    SIGTERM, so those are named only when no worker ended otherwise."""
    ended = {pid: process.exitcode for pid, process in workers.items() if process.exitcode not in (None, 0)}
    first = {pid: code for pid, code in ended.items() if code != -signal.SIGTERM} or ended
    if not first:
        return "a worker process died"
    return "; ".join(f"worker process {pid} {describe_exit(code)}" for pid, code in sorted(first.items()))


def run_tasks(
    function: Callable[[Task], Result], tasks: Sequence[Task], jobs: int, keep: Callable[[Result], None]
) -> bool:
    """``function`` on every task, here when ``jobs`` is 1, else in ``jobs`` spawned processes;
    ``keep`` receives each result as it finishes. Returns whether Ctrl-C stopped the run (the
    tasks not started are cancelled; what ``keep`` received stands). A worker that dies raises
    :class:`WorkerDiedError` naming it, after the pool has stopped the others."""
    try:
        if jobs == 1:
            for task in tasks:
                keep(function(task))
        else:
            context = multiprocessing.get_context("spawn")  # numba's threads do not survive fork
            finished = 0
            with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
                futures = [pool.submit(function, task) for task in tasks]
                # the worker processes, kept to name the one that dies (the pool forgets them)
                workers = dict(getattr(pool, "_processes", None) or {})
                try:
                    for future in as_completed(futures):
                        result = future.result()
                        finished += 1
                        keep(result)
                except BrokenProcessPool:
                    for future in futures:
                        future.cancel()
                    # The pool's own thread reaps the dead workers; until it has, a worker's exit
                    # code can read as "still running". Its shutdown waits for that thread.
                    pool.shutdown(wait=True)
                    raise WorkerDiedError(
                        f"{_dead_workers(workers)}, so the run stopped after {finished} of {len(tasks)} tasks"
                    ) from None
                except KeyboardInterrupt:
                    for future in futures:
                        future.cancel()
                    raise
    except KeyboardInterrupt:
        return True
    return False


class ResultLog(Generic[Result]):
    """The results of a run of tasks as they finish: kept in :attr:`results`, each appended to a
    JSONL file (``path``; None: none) as ``line(result)`` and counted on a progress bar of
    ``total`` ``noun`` (``postfix``: the bar's note on the latest result)."""

    def __init__(
        self,
        path: Path | None,
        total: int,
        noun: str,
        unit: str,
        line: Callable[[Result], Any],
        postfix: Callable[[Result], str] | None = None,
    ) -> None:
        self.results: list[Result] = []
        self.noun = noun
        self._line = line
        self._postfix = postfix
        self._file = path.open("w") if path is not None else None
        self._bar = progress_bar(total, noun, unit)

    def keep(self, result: Result) -> None:
        self.results.append(result)
        if self._file is not None:
            self._file.write(json.dumps(self._line(result)) + "\n")
            self._file.flush()
        if self._bar is not None:
            self._bar.update(1)
            if self._postfix is not None:
                self._bar.set_postfix_str(self._postfix(result))

    def run(self, function: Callable[[Task], Result], tasks: Sequence[Task], jobs: int) -> bool:
        """:func:`run_tasks` keeping every result here, then the file and the bar closed; whether
        Ctrl-C stopped the run (said on stderr with the count of finished ones)."""
        try:
            interrupted = run_tasks(function, tasks, jobs, self.keep)
            if interrupted:
                print(f"\ninterrupted: reporting the {len(self.results)} finished {self.noun}", file=sys.stderr)
        finally:
            if self._file is not None:
                self._file.close()
            if self._bar is not None:
                self._bar.close()
        return interrupted
