"""Where the files coopmcl ships live: the built-in office and the real maps (each with its
``SOURCE.md`` giving origin and licence)."""

from __future__ import annotations

from pathlib import Path

DATA_DIR = Path(__file__).resolve().parent / "data"
MAPS_DIR = DATA_DIR / "maps"

#: Maps shipped with the package, by short name → map_server YAML.
BUILTIN_MAPS: dict[str, Path] = {
    "office": MAPS_DIR / "office" / "office.yaml",
    "intel-lab": MAPS_DIR / "intel-lab" / "intel-lab.yaml",
    "lse-arena": MAPS_DIR / "lse-arena" / "lse_arena.yaml",
    "nav2-depot": MAPS_DIR / "nav2-depot" / "depot.yaml",
    "nav2-turtlebot3-world": MAPS_DIR / "nav2-turtlebot3-world" / "turtlebot3_world.yaml",
    "nav2-warehouse": MAPS_DIR / "nav2-warehouse" / "warehouse.yaml",
    "willow-garage-office": MAPS_DIR / "willow-garage-office" / "willow-2010-02-18-0.10.yaml",
}

#: Maps of real buildings shipped unchanged from public projects (the Intel lab map is coopmcl's
#: own, built from a real log: see its SOURCE.md).
REAL_MAPS = tuple(name for name in BUILTIN_MAPS if name not in ("office", "intel-lab"))

#: Names of generated offices start with this, then the seed (``procedural-office-7``).
PROCEDURAL_PREFIX = "procedural-office-"


def map_path(name_or_path: str | Path) -> Path:
    """A built-in map's name (``"office"``, ``"willow-garage-office"``, …), a procedural office's
    (``"procedural-office-<seed>"``, generated on first use: :mod:`coopmcl_env.world.procedural_office`)
    or a path to a map_server YAML → the YAML path. A path that does not exist is an error naming it."""
    if isinstance(name_or_path, str) and name_or_path in BUILTIN_MAPS:
        return BUILTIN_MAPS[name_or_path]
    if isinstance(name_or_path, str) and name_or_path.startswith(PROCEDURAL_PREFIX):
        from coopmcl_env.world.procedural_office import procedural_map_path

        return procedural_map_path(name_or_path)
    path = Path(name_or_path)
    if not path.is_file():
        known = ", ".join(BUILTIN_MAPS)
        raise FileNotFoundError(
            f"map {str(name_or_path)!r}: no such file, and not a built-in map ({known}) "
            f"nor a procedural office ({PROCEDURAL_PREFIX}<seed>, {PROCEDURAL_PREFIX}twins-<seed>)"
        )
    return path
