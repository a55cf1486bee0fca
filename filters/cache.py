"""Where coopmcl keeps what is expensive to compute and cheap to keep: ``$COOPMCL_CACHE_DIR``,
else ``$XDG_CACHE_HOME/coopmcl``, else ``~/.cache/coopmcl``. Entries are keyed by content
hashes (and a format version), so a changed map or protocol never reads a stale entry."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray


def user_cache_dir() -> Path:
    explicit = os.environ.get("COOPMCL_CACHE_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "coopmcl"


def load_array(path: Path, shape: tuple[int, ...], dtype: np.dtype) -> NDArray | None:
    """A cached array as a read-only memory map (processes share its pages), or ``None`` when it
    is absent or not of the expected shape and dtype (then the caller rebuilds it)."""
    try:
        array = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError):
        return None
    if array.shape != tuple(shape) or array.dtype != np.dtype(dtype):
        return None
    return array


def save_array(path: Path, array: NDArray) -> bool:
    """Write atomically (temporary file, then rename), so a concurrent reader never sees half a
    file. Returns False, silently for the caller but harmlessly, when the folder is not writable:
    the cache is an optimisation, not a requirement."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".tmp", delete=False) as handle:
            np.save(handle, np.ascontiguousarray(array), allow_pickle=False)
            temporary = Path(handle.name)
        temporary.replace(path)
        return True
    except OSError:
        return False
