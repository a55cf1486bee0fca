"""Where coopmcl keeps what is expensive to compute and cheap to keep: ``$COOPMCL_CACHE_DIR``,
else ``$XDG_CACHE_HOME/coopmcl``, else ``~/.cache/coopmcl``. Entries are keyed by content
hashes (and a format version), so a changed map or protocol never reads a stale entry.

A cache entry cannot lie: each carries a SHA-256 checksum of its content and the key of the
inputs it was built from (an array in a ``<file>.sha256`` sidecar, a JSON document in its own
``checksum`` field, a generated folder in a ``checksums.json`` manifest). An entry whose checksum
or key does not match, that has none, or that cannot be parsed is reported by a
:class:`CacheWarning` naming the file, then rebuilt and rewritten — never used, never a
traceback. A build takes an exclusive lock on ``<entry>.lock`` (:func:`entry_lock`), so that
concurrent processes asking for the same entry build it once: the others wait and read it.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import tempfile
import warnings
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: The hash every checksum of the cache uses (hardware-accelerated SHA-256 on common processors).
CHECKSUM_ALGORITHM = "sha256"
#: The field of a JSON document holding its checksum (:func:`with_json_checksum`).
CHECKSUM_FIELD = "checksum"
#: The manifest of a generated folder (:func:`cached_folder`).
MANIFEST_NAME = "checksums.json"
_SIDECAR_FORMAT = "coopmcl.cache_checksum"


class CacheWarning(UserWarning):
    """A cache entry that could not be trusted (its file is named in the message); it is rebuilt."""


def user_cache_dir() -> Path:
    explicit = os.environ.get("COOPMCL_CACHE_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "coopmcl"


def distrust(path: Path | str, reason: str) -> None:
    """Say that the entry ``path`` is not used, and why: a :class:`CacheWarning` naming it."""
    warnings.warn(f"{path}: {reason}; rebuilding it", CacheWarning, stacklevel=3)


@contextlib.contextmanager
def entry_lock(path: Path) -> Iterator[None]:
    """An exclusive lock (``fcntl.flock``) on ``<path>.lock`` for as long as the block runs, so
    that one process builds the entry while the others wait. Where the folder cannot be written
    the block runs unlocked: the cache is an optimisation, not a requirement."""
    lock_path = path.with_name(path.name + ".lock")
    try:
        lock_path.parent.mkdir(parents=True, exist_ok=True)
        handle = open(lock_path, "a+b")  # noqa: SIM115 - held across the yield
    except OSError:
        yield
        return
    try:
        fcntl.flock(handle, fcntl.LOCK_EX)
        yield
    finally:
        handle.close()  # closing releases the lock


# ---------------------------------------------------------------------- checksums
def bytes_checksum(data: bytes | memoryview) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.new(CHECKSUM_ALGORITHM, data).hexdigest()


def file_checksum(handle: Any) -> str:
    """Hex SHA-256 of an open binary file's whole content (read from its start)."""
    handle.seek(0)
    return hashlib.file_digest(handle, CHECKSUM_ALGORITHM).hexdigest()


def json_checksum(document: Mapping[str, Any]) -> str:
    """Checksum of a JSON document's canonical form (sorted keys, no spaces), its own
    :data:`CHECKSUM_FIELD` left out. Floats print as their shortest round-trip repr, so the
    checksum of a file read back is that of the document written."""
    content = {k: v for k, v in document.items() if k != CHECKSUM_FIELD}
    canonical = json.dumps(content, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=True)
    return bytes_checksum(canonical.encode("ascii"))


def with_json_checksum(document: Mapping[str, Any]) -> dict[str, Any]:
    """``document`` with its :data:`CHECKSUM_FIELD` (re)computed, placed last."""
    content = {k: v for k, v in document.items() if k != CHECKSUM_FIELD}
    return {**content, CHECKSUM_FIELD: {CHECKSUM_ALGORITHM: json_checksum(content)}}


def json_checksum_problem(document: Any, *, required: bool = True) -> str | None:
    """Why ``document``'s checksum field does not vouch for it (``None``: it does). A document
    without the field passes when not ``required`` (a file a user wrote by hand)."""
    if not isinstance(document, Mapping):
        return f"expected a JSON object, got {type(document).__name__}"
    recorded = document.get(CHECKSUM_FIELD)
    if recorded is None:
        return "it has no checksum" if required else None
    if not isinstance(recorded, Mapping) or not isinstance(recorded.get(CHECKSUM_ALGORITHM), str):
        return f"its {CHECKSUM_FIELD!r} field is not {{{CHECKSUM_ALGORITHM!r}: <hex digest>}}"
    if recorded[CHECKSUM_ALGORITHM] != json_checksum(document):
        return "its content does not match its checksum (edited or damaged)"
    return None


# ---------------------------------------------------------------------- arrays
def _sidecar(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def _read_sidecar(path: Path) -> tuple[dict[str, Any] | None, str | None]:
    """The checksum record beside ``path``, or why there is none usable."""
    sidecar = _sidecar(path)
    try:
        record = json.loads(sidecar.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None, f"it has no checksum ({sidecar.name} is missing)"
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        return None, f"its checksum file {sidecar} cannot be read ({err})"
    if not isinstance(record, dict) or record.get("format") != _SIDECAR_FORMAT or not isinstance(
        record.get(CHECKSUM_ALGORITHM), str
    ):
        return None, f"its checksum file {sidecar} is not a coopmcl checksum record"
    return record, None


def _open_verified_array(
    path: Path, key: str, shape: tuple[int, ...], dtype: np.dtype
) -> tuple[NDArray | None, str | None]:
    """The array in ``path`` mapped read-only once its bytes match the sidecar's checksum and
    key: ``(array, None)``; else ``(None, why)``, ``why`` None for a plain miss (no file)."""
    try:
        handle = open(path, "rb")  # noqa: SIM115 - np.memmap keeps its own reference
    except FileNotFoundError:
        return None, None
    except OSError as err:
        return None, f"it cannot be read ({err.strerror or err})"
    with handle:
        record, problem = _read_sidecar(path)
        if record is None:
            return None, problem
        if record.get("key") != key:
            return None, f"its checksum file records the key {record.get('key')!r}, not {key!r}"
        # Hash and map the same open file: a concurrent rename cannot slip another in between.
        if file_checksum(handle) != record[CHECKSUM_ALGORITHM]:
            return None, "its content does not match its checksum (damaged or overwritten)"
        try:
            handle.seek(0)
            version = np.lib.format.read_magic(handle)
            if version == (1, 0):
                header = np.lib.format.read_array_header_1_0(handle)
            else:
                header = np.lib.format.read_array_header_2_0(handle)
            file_shape, fortran, file_dtype = header
            if tuple(file_shape) != tuple(shape) or file_dtype != np.dtype(dtype) or fortran:
                want = f"{np.dtype(dtype)} {tuple(shape)}"
                return None, f"it holds a {file_dtype} array of shape {tuple(file_shape)}, not {want}"
            array = np.memmap(handle, dtype=file_dtype, mode="r", shape=tuple(file_shape), offset=handle.tell())
        except (OSError, ValueError, EOFError) as err:
            return None, f"it is not a readable .npy file ({err})"
    return array, None


def save_array(path: Path, array: NDArray, key: str) -> bool:
    """Write ``array`` and its checksum sidecar, each atomically (temporary file, then rename).
    Returns False when the folder is not writable: the cache is an optimisation, not a requirement."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".tmp", delete=False) as handle:
            np.save(handle, np.ascontiguousarray(array), allow_pickle=False)
            temporary = Path(handle.name)
        with open(temporary, "rb") as written:
            digest = file_checksum(written)
        record = {"format": _SIDECAR_FORMAT, "key": key, CHECKSUM_ALGORITHM: digest, "bytes": temporary.stat().st_size}
        _write_text_atomically(_sidecar(path), json.dumps(record) + "\n")
        temporary.replace(path)
        return True
    except OSError:
        return False


def cached_array(
    path: Path, key: str, shape: tuple[int, ...], dtype: np.dtype, build: Callable[[], NDArray]
) -> tuple[NDArray, bool]:
    """The array cached in ``path`` (mapped read-only, so processes share its pages) and True,
    or ``build()``'s result, written there, and False.

    An entry that fails its checksum or key is reported (:class:`CacheWarning`) and rebuilt.
    Concurrent callers build it once: the first to take :func:`entry_lock` builds, the others
    wait, then find the entry complete."""
    array, _ = _open_verified_array(path, key, shape, dtype)  # the common case needs no lock
    if array is not None:
        return array, True
    with entry_lock(path):
        array, problem = _open_verified_array(path, key, shape, dtype)
        if array is not None:
            return array, True
        if problem is not None:
            distrust(path, problem)
        built = build()
        save_array(path, built, key)
        return built, False


# ---------------------------------------------------------------------- JSON documents
def read_json_entry(path: Path, *, required: bool = True) -> tuple[dict[str, Any] | None, str | None]:
    """The JSON object in ``path`` once its checksum vouches for it: ``(document, None)``; else
    ``(None, why)``, ``why`` None when the file does not exist. Never raises for bad content
    (truncated, not UTF-8, not an object, edited)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None, None
    except OSError as err:
        return None, f"it cannot be read ({err.strerror or err})"
    except UnicodeDecodeError as err:
        return None, f"not UTF-8 text (byte {err.start}: a damaged or binary file)"
    try:
        document = json.loads(text)
    except json.JSONDecodeError as err:
        return None, f"not valid JSON (line {err.lineno}: {err.msg})"
    problem = json_checksum_problem(document, required=required)
    return (None, problem) if problem is not None else (document, None)


def write_json_entry(path: Path, document: Mapping[str, Any]) -> Path:
    """Write ``document`` with its checksum field, atomically, in the layout of a hand-readable
    file (two-space indent)."""
    _write_text_atomically(path, json.dumps(with_json_checksum(document), indent=2) + "\n")
    return path


def _write_text_atomically(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile("w", dir=path.parent, suffix=".tmp", delete=False, encoding="utf-8") as handle:
        handle.write(text)
        temporary = Path(handle.name)
    temporary.replace(path)


# ---------------------------------------------------------------------- generated folders
def folder_checksums(folder: Path) -> dict[str, str]:
    """Checksum of every file in ``folder`` (its manifest aside), by name."""
    sums = {}
    for item in sorted(folder.iterdir()):
        if item.is_file() and item.name != MANIFEST_NAME:
            with open(item, "rb") as handle:
                sums[item.name] = file_checksum(handle)
    return sums


def folder_problem(folder: Path, key: str) -> str | None:
    """Why the generated ``folder`` cannot be trusted (``None``: its manifest vouches for every
    file, and it was built from ``key``). The message names the file at fault."""
    manifest = folder / MANIFEST_NAME
    try:
        record = json.loads(manifest.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return f"{manifest}: missing (no checksum)"
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        return f"{manifest}: cannot be read ({err})"
    files = record.get("files") if isinstance(record, dict) else None
    if not isinstance(files, dict):
        return f"{manifest}: not a coopmcl checksum manifest"
    if record.get("key") != key:
        return f"{manifest}: built from {record.get('key')!r}, not {key!r}"
    present = folder_checksums(folder)
    for name, digest in files.items():
        if name not in present:
            return f"{folder / name}: missing"
        if present[name] != digest:
            return f"{folder / name}: content does not match its checksum (damaged or edited)"
    extra = sorted(set(present) - set(files))
    if extra:
        return f"{folder / extra[0]}: not in the manifest"
    return None


def cached_folder(folder: Path, key: str, build: Callable[[Path], None]) -> Path:
    """``folder``, generated by ``build(staging folder)`` unless its manifest vouches for it.

    A folder that fails its manifest is reported (:class:`CacheWarning`, naming the file at
    fault) and generated again. The new folder is written beside it and renamed into place, so
    that readers see a complete folder; concurrent callers generate it once (:func:`entry_lock`)."""
    if folder_problem(folder, key) is None:
        return folder
    with entry_lock(folder):
        problem = folder_problem(folder, key)
        if problem is None:
            return folder
        if folder.exists():
            warnings.warn(f"{problem}; generating {folder} again", CacheWarning, stacklevel=2)
        folder.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
        try:
            build(staging)
            record = {"key": key, "files": folder_checksums(staging)}
            (staging / MANIFEST_NAME).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
            if folder.exists():
                discarded = Path(tempfile.mkdtemp(prefix=f".{folder.name}-old-", dir=folder.parent))
                os.rename(folder, discarded / folder.name)
                os.rename(staging, folder)
                shutil.rmtree(discarded, ignore_errors=True)
            else:
                os.rename(staging, folder)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return folder
