"""Caches that cannot lie: every cached artefact carries a checksum and its inputs' key; a damaged,
edited, unparseable or unchecksummed entry is a warning naming the file and is rebuilt; concurrent
builds of one entry happen once; ``COOPMCL_CACHE_DIR`` moves every cache."""

from __future__ import annotations

import json
import multiprocessing
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from coopmcl_env.world.office import OFFICE_SCENARIO_PATH
from filters.cache import (
    CHECKSUM_FIELD,
    MANIFEST_NAME,
    CacheWarning,
    cached_array,
    json_checksum_problem,
    user_cache_dir,
    write_json_entry,
)
from filters.maps import OccupancyGrid, load_map
from filters.raycast import RangeTable

BOX = np.ones((24, 30), dtype=bool)
BOX[2:-2, 2:-2] = False
BOX[10:14, 8:20] = True


def _box_grid() -> OccupancyGrid:
    return OccupancyGrid(np.where(BOX, 100, 0).astype(np.int8), 0.1, (0.0, 0.0), name="box")


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("COOPMCL_CACHE_DIR", str(folder))
    RangeTable.clear_cache()
    yield folder
    RangeTable.clear_cache()


def _table_file(cache_dir: Path) -> Path:
    (path,) = (cache_dir / "range-tables").glob("*.npy")
    return path


def _fresh_table() -> RangeTable:
    RangeTable.clear_cache()
    return RangeTable.for_grid(_box_grid(), 3.0, n_headings=36)


# ---------------------------------------------------------------------- arrays
def test_an_array_entry_is_built_once_then_mapped(tmp_path):
    builds = []

    def build():
        builds.append(1)
        return np.arange(12, dtype=np.uint16).reshape(3, 4)

    path = tmp_path / "entry.npy"
    first, mapped = cached_array(path, "k1", (3, 4), np.dtype(np.uint16), build)
    assert not mapped and path.is_file() and path.with_name("entry.npy.sha256").is_file()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again, mapped = cached_array(path, "k1", (3, 4), np.dtype(np.uint16), build)
    assert mapped and len(builds) == 1 and np.array_equal(again, first) and not again.flags.writeable
    # another key for the same file (inputs changed): not trusted, rebuilt
    with pytest.warns(CacheWarning, match=r"entry\.npy: .*key"):
        _, mapped = cached_array(path, "k2", (3, 4), np.dtype(np.uint16), build)
    assert not mapped and len(builds) == 2


def _damage_body(path: Path) -> None:
    """Keep the .npy header (valid), replace the body by other bytes of the same length."""
    data = bytearray(path.read_bytes())
    body = len(data) - np.load(path, mmap_mode="r").nbytes
    data[body:] = np.random.default_rng(0).integers(0, 256, len(data) - body, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "damage, reason",
    [
        (_damage_body, "does not match its checksum"),
        (lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]), "does not match its checksum"),
        (lambda p: p.with_name(p.name + ".sha256").unlink(), "has no checksum"),
        (lambda p: p.with_name(p.name + ".sha256").write_bytes(b"\xff\xfe garbage"), "checksum file"),
        (lambda p: p.with_name(p.name + ".sha256").write_text('{"format": "coopmcl.cache_checksum"'), "checksum file"),
    ],
    ids=["garbage-body", "truncated", "no-checksum", "binary-checksum-file", "truncated-checksum-file"],
)
def test_a_damaged_range_table_is_named_rebuilt_and_rewritten(cache_dir, damage, reason):
    built = _fresh_table()
    assert built.source == "built"
    path = _table_file(cache_dir)
    damage(path)
    with pytest.warns(CacheWarning, match=rf"{path.name}: .*{reason}.*rebuilding"):
        rebuilt = _fresh_table()
    assert rebuilt.source == "built" and np.array_equal(rebuilt.table, built.table)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mapped = _fresh_table()  # rewritten: trusted again
    assert mapped.source == str(path) and np.array_equal(mapped.table, built.table)


def test_a_bad_npy_header_with_a_matching_checksum_is_still_refused(cache_dir):
    """A file of the right checksum but another shape (e.g. written by a bug) is not mapped."""
    _fresh_table()
    path = _table_file(cache_dir)
    sidecar = path.with_name(path.name + ".sha256")
    record = json.loads(sidecar.read_text())
    np.save(path, np.zeros((3, 3), np.uint16))
    import hashlib

    record["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    sidecar.write_text(json.dumps(record))
    with pytest.warns(CacheWarning, match=r"shape \(3, 3\)"):
        assert _fresh_table().source == "built"
    path.write_bytes(b"\x93NUMPY garbage header")
    record["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    sidecar.write_text(json.dumps(record))
    with pytest.warns(CacheWarning, match="not a readable .npy file"):
        assert _fresh_table().source == "built"


def _build_box_table(cache: str, barrier, sources) -> None:
    """Child process: build the box's table once every process is ready, slowly, so that the
    builds would overlap without the lock."""
    import os
    import time

    os.environ["COOPMCL_CACHE_DIR"] = cache
    import filters.raycast as raycast

    compiled = raycast._build_table

    def slow_build(*args):
        time.sleep(1.0)
        compiled(*args)

    raycast._build_table = slow_build
    barrier.wait()
    sources.put(raycast.RangeTable.for_grid(_box_grid(), 3.0, n_headings=36).source)


def test_concurrent_processes_build_a_table_once(cache_dir):
    context = multiprocessing.get_context("spawn")
    barrier, sources = context.Barrier(2), context.Queue()
    workers = [context.Process(target=_build_box_table, args=(str(cache_dir), barrier, sources)) for _ in range(2)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(120)
    assert [w.exitcode for w in workers] == [0, 0]
    found = sorted(sources.get(timeout=5) for _ in workers)
    path = _table_file(cache_dir)
    assert found == sorted(["built", str(path)]), "one process built the table, the other waited and mapped it"
    assert path.with_name(path.name + ".lock").exists()


# ---------------------------------------------------------------------- calibrations
@pytest.fixture
def office_copy(tmp_path):
    """The built-in office's scenario, map and shipped calibration in a folder of their own."""
    folder = tmp_path / "office"
    shutil.copytree(OFFICE_SCENARIO_PATH.parent, folder)
    from coopmcl_env.world.scenario import load_scenario

    return load_scenario(folder / OFFICE_SCENARIO_PATH.name)


@pytest.fixture
def fake_calibration(monkeypatch):
    """Self-calibration replaced by the exact cameras (with the provenance a run records)."""
    import coopmcl_env.calibration_runs as runs

    calls: list[str] = []

    def fake(scenario, camera_id, seed, camera_mode="image", **_):
        calls.append(camera_id)
        model = runs.exact_camera_models(scenario)[camera_id]
        provenance = {"scenario_hash": runs.scenario_hash(scenario), "protocol_version": runs.PROTOCOL_VERSION,
                      "seed": seed, "camera_mode": camera_mode}
        return model.with_detection_model(model.detection_sigma, model.detection_probability,
                                          provenance=provenance), {}

    monkeypatch.setattr(runs, "self_calibrate", fake)
    return calls


def test_the_shipped_calibrations_carry_a_checksum_and_load_without_recalibrating(office_copy, fake_calibration):
    from coopmcl_env.calibration_runs import robot_camera_models, shipped_calibration_dir

    for path in sorted(shipped_calibration_dir(office_copy).glob("*.json")):
        assert json_checksum_problem(json.loads(path.read_text())) is None, path
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        models = robot_camera_models(office_copy, cache_dir="/nonexistent-cache-must-not-be-used")
    assert set(models) == {"cam1", "cam2"} and fake_calibration == []


def _edit_f(path: Path) -> None:
    document = json.loads(path.read_text())
    document["calibration"]["f"] *= 1.5
    path.write_text(json.dumps(document, indent=2))


def _drop_checksum(path: Path) -> None:
    document = json.loads(path.read_text())
    del document[CHECKSUM_FIELD]
    path.write_text(json.dumps(document, indent=2))


def _wrong_keys(path: Path) -> None:
    document = json.loads(path.read_text())
    del document["calibration"]
    write_json_entry(path, document)  # a valid checksum over an unusable document


@pytest.mark.parametrize(
    "damage, reason",
    [
        (_edit_f, "does not match its checksum"),
        (lambda p: p.write_text(p.read_text()[:300]), "not valid JSON"),
        (lambda p: p.write_bytes(b"\x00\xff\xfe\x9c" * 50), "not UTF-8"),
        (_wrong_keys, "missing key 'calibration'"),
        (_drop_checksum, "no checksum"),
    ],
    ids=["f-edited", "truncated", "binary", "wrong-keys", "no-checksum"],
)
def test_a_bad_calibration_file_is_named_and_the_camera_recalibrated(office_copy, fake_calibration, tmp_path,
                                                                      damage, reason):
    from coopmcl_env.calibration_runs import robot_camera_models, scenario_hash, shipped_calibration_dir

    shipped = shipped_calibration_dir(office_copy) / "cam1.json"
    damage(shipped)
    cache = tmp_path / "calibration-cache"
    with pytest.warns(CacheWarning, match=rf"cam1\.json: .*{reason}"):
        models = robot_camera_models(office_copy, cache_dir=cache)
    assert fake_calibration == ["cam1"] and set(models) == {"cam1", "cam2"}
    cached = cache / scenario_hash(office_copy) / "seed0-image" / "cam1.json"
    assert json_checksum_problem(json.loads(cached.read_text())) is None
    # the cache entry is damaged the same way: named, recalibrated, rewritten
    damage(cached)
    with pytest.warns(CacheWarning, match=rf"seed0-image/cam1\.json: .*{reason}"):
        robot_camera_models(office_copy, cache_dir=cache)
    assert fake_calibration == ["cam1", "cam1"]
    assert json_checksum_problem(json.loads(cached.read_text())) is None
    robot_camera_models(office_copy, cache_dir=cache)
    assert fake_calibration == ["cam1", "cam1"], "a sound cache entry is used"


def test_a_cached_calibration_of_another_seed_is_not_used(office_copy, fake_calibration, tmp_path):
    from coopmcl_env.calibration_runs import robot_camera_models, scenario_hash, shipped_calibration_dir

    shutil.rmtree(shipped_calibration_dir(office_copy))
    cache = tmp_path / "calibration-cache"
    robot_camera_models(office_copy, seed=0, cache_dir=cache)
    folder = cache / scenario_hash(office_copy)
    shutil.copytree(folder / "seed0-image", folder / "seed1-image")
    with pytest.warns(CacheWarning, match=r"seed1-image/cam1\.json: made for seed 0, not 1"):
        robot_camera_models(office_copy, seed=1, cache_dir=cache)


def test_a_user_calibration_file_edited_by_hand_is_refused_by_name(office_copy, tmp_path):
    from coopmcl_env.calibration_runs import shipped_calibration_dir
    from filters.cameras import CalibratedCamera

    path = shipped_calibration_dir(office_copy) / "cam1.json"
    _edit_f(path)
    with pytest.raises(ValueError, match=r"cam1\.json: .*does not match its checksum.*delete its 'checksum' field"):
        CalibratedCamera.load(path, office_copy.grid)
    _drop_checksum(path)
    assert CalibratedCamera.load(path, office_copy.grid).n_pairs > 0  # a hand-written file loads
    with pytest.raises(ValueError, match="no checksum"):
        CalibratedCamera.load(path, office_copy.grid, require_checksum=True)


def test_calibrations_honour_the_cache_variable(office_copy, fake_calibration, cache_dir):
    from coopmcl_env.calibration_runs import robot_camera_models, scenario_hash, shipped_calibration_dir

    shutil.rmtree(shipped_calibration_dir(office_copy))
    robot_camera_models(office_copy, camera_mode="geometric")
    assert user_cache_dir() == cache_dir
    assert (cache_dir / scenario_hash(office_copy) / "seed0-geometric" / "cam2.json").is_file()


# ---------------------------------------------------------------------- generated maps
def test_procedural_maps_and_the_paper_corridor_honour_the_cache_variable(cache_dir):
    from coopmcl_env.assets import map_path
    from coopmcl_env.world.paper_corridor import corridor_scenario_path

    path = map_path("procedural-office-4")
    assert cache_dir in path.parents and (path.parent / MANIFEST_NAME).is_file()
    corridor = corridor_scenario_path()
    assert cache_dir in corridor.parents and (corridor.parent / MANIFEST_NAME).is_file()


@pytest.mark.parametrize(
    "damage, reason",
    [
        (lambda f: (f / "procedural-office-6.pgm").write_bytes(b"P5 garbage"), r"procedural-office-6\.pgm: content"),
        (lambda f: (f / "procedural-office-6.yaml").unlink(), r"procedural-office-6\.yaml: missing"),
        (lambda f: (f / MANIFEST_NAME).unlink(), rf"{MANIFEST_NAME}: missing"),
        (lambda f: (f / MANIFEST_NAME).write_bytes(b"\xff\x00"), rf"{MANIFEST_NAME}: cannot be read"),
    ],
    ids=["garbage-image", "missing-yaml", "no-manifest", "binary-manifest"],
)
def test_a_damaged_procedural_map_is_named_and_generated_again(tmp_path, damage, reason):
    from coopmcl_env.world.procedural_office import generate_office, procedural_map_path

    path = procedural_map_path("procedural-office-6", cache_dir=tmp_path)
    damage(path.parent)
    with pytest.warns(CacheWarning, match=reason):
        again = procedural_map_path("procedural-office-6", cache_dir=tmp_path)
    assert again == path and np.array_equal(load_map(path).data, generate_office(6).data)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        procedural_map_path("procedural-office-6", cache_dir=tmp_path)


def test_a_damaged_paper_corridor_is_named_and_written_again(tmp_path):
    from coopmcl_env.world.paper_corridor import NAME, build_corridor_grid, corridor_scenario_path

    path = corridor_scenario_path(tmp_path / "corridor")
    (path.parent / f"{NAME}.yaml").write_text("image: elsewhere.pgm\n")
    with pytest.warns(CacheWarning, match=rf"{NAME}\.yaml: content does not match"):
        corridor_scenario_path(tmp_path / "corridor")
    assert np.array_equal(load_map(path.parent / f"{NAME}.yaml").data, build_corridor_grid().data)

