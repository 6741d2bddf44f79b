"""Dataset generation: determinism, kill -9 and resume, checksums, and what the samples hold."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from npfield_wb.footprint import preset
from npfield_wb.learning.dataset import DatasetConfig, shard_name
from npfield_wb.learning.generation import generate_dataset, inspect_dataset
from npfield_wb.learning.shard_io import read_npz
from npfield_wb.maps import MapGeneratorConfig, generate_map
from npfield_wb.potential.whole_body_distance import WholeBodyDistance

SMALL = dict(
    shards=5,
    maps_per_shard=1,
    windows_per_map=2,
    arms_per_shard=4,
    arms_per_window=2,
    poses_per_arm=20,
)
CLI_FLAGS = [
    "--shards",
    "5",
    "--maps-per-shard",
    "1",
    "--windows-per-map",
    "2",
    "--arms-per-shard",
    "4",
    "--arms-per-window",
    "2",
    "--poses-per-arm",
    "20",
]


def checksums(folder):
    manifest = json.loads((folder / "manifest.json").read_text())
    return {k: v["sha256"] for k, v in manifest["shards"].items()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    folder = tmp_path_factory.mktemp("reference")
    generate_dataset(DatasetConfig(**SMALL), folder, workers=1)
    return folder


def test_same_seed_gives_byte_identical_shards_with_any_worker_count(reference, tmp_path):
    generate_dataset(DatasetConfig(**SMALL), tmp_path, workers=2)
    assert checksums(tmp_path) == checksums(reference)
    for index in range(SMALL["shards"]):
        name = shard_name(index)
        assert (tmp_path / name).read_bytes() == (reference / name).read_bytes()
    other = tmp_path / "other-seed"
    generate_dataset(DatasetConfig(**{**SMALL, "shards": 1, "seed": 1}), other, workers=1)
    assert checksums(other)["0"] != checksums(reference)["0"]


def cli_generate(folder, *extra):
    return [
        sys.executable,
        "-m",
        "npfield_wb",
        "dataset",
        "generate",
        "--out",
        str(folder),
        *CLI_FLAGS,
        "--workers",
        "1",
        *extra,
    ]


def test_kill_minus_nine_then_resume_loses_and_duplicates_nothing(tmp_path):
    # Both runs in fresh processes: shards made in this test process can differ once other
    # tests have measured whole-body distances here (a known defect, docs/benchmarks.md).
    reference = tmp_path / "reference"
    subprocess.run(cli_generate(reference), check=True, capture_output=True, timeout=300)
    folder = tmp_path / "killed"
    command = cli_generate(folder)
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not (folder / shard_name(0)).exists():
        time.sleep(0.02)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    done_before = set(checksums(folder)) if (folder / "manifest.json").exists() else set()
    assert len(done_before) < SMALL["shards"], "killed too late to test resuming"
    result = subprocess.run(
        [*command, "--resume", "--json"], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["samples"] == SMALL["shards"] * 2 * 2 * 20
    assert checksums(folder) == checksums(reference)
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        ["manifest.json", *(shard_name(i) for i in range(SMALL["shards"]))]
    )


def test_resume_removes_what_a_killed_run_left_half_written(reference, tmp_path):
    folder = tmp_path / "copy"
    shutil.copytree(reference, folder)
    (folder / "manifest.json.tmp4242").write_text('{"half": ')
    (folder / f"{shard_name(1)}.tmp4242").write_bytes(b"PK")
    generate_dataset(DatasetConfig(**SMALL), folder, workers=1, resume=True)
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        ["manifest.json", *(shard_name(i) for i in range(SMALL["shards"]))]
    )
    assert checksums(folder) == checksums(reference)


def test_inspect_verifies_checksums_and_resume_repairs(reference, tmp_path):
    report = inspect_dataset(reference)
    assert report["checksums_ok"] and report["samples"] == 5 * 2 * 2 * 20
    assert report["maps"] == 5 and report["arm_configs"] >= 4
    assert report["in_band_fraction"] >= 0.7
    assert 0 <= report["label"]["min"] <= report["label"]["max"] <= 15 * np.pi
    folder = tmp_path / "copy"
    folder.mkdir()
    for path in reference.iterdir():
        (folder / path.name).write_bytes(path.read_bytes())
    shard = folder / shard_name(2)
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    report = inspect_dataset(folder)
    assert not report["checksums_ok"] and report["corrupt_shards"] == [2]
    cli = subprocess.run(
        [sys.executable, "-m", "npfield_wb", "dataset", "inspect", str(folder)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert cli.returncode == 1 and "FAILED" in cli.stdout
    generate_dataset(DatasetConfig(**SMALL), folder, resume=True)
    assert checksums(folder) == checksums(reference) and inspect_dataset(folder)["checksums_ok"]


def test_refuses_to_overwrite_or_mix_configs(reference, tmp_path):
    from npfield_wb import InputError

    with pytest.raises(InputError, match="--resume"):
        generate_dataset(DatasetConfig(**SMALL), reference)
    with pytest.raises(InputError, match="another config"):
        generate_dataset(DatasetConfig(**{**SMALL, "seed": 9}), reference, resume=True)


def test_a_seed_that_is_not_a_non_negative_integer_is_refused_before_anything_is_written():
    from npfield_wb import InputError

    for bad in (-1, 1.5, True):
        with pytest.raises(InputError, match="seed must be a non-negative integer"):
            DatasetConfig(**{**SMALL, "seed": bad})
    assert DatasetConfig(**{**SMALL, "seed": np.int64(3)}).seed == 3


def test_samples_hold_what_they_claim(robot, reference):
    arrays = read_npz(reference / shard_name(0))
    config = DatasetConfig(**SMALL)
    pc = config.potential
    n = len(arrays["label"])
    assert n == 2 * 2 * 20
    for key, shape in [
        ("pose", (n, 3)),
        ("gradient", (n, 3)),
        ("distance", (n,)),
        ("windows", (2, 50, 50)),
        ("footprints", (4, 50, 50)),
        ("arm_q", (4, 6)),
    ]:
        assert arrays[key].shape == shape, key
    np.testing.assert_allclose(arrays["label"], pc.potential(arrays["distance"]))
    # Presets first, then random valid configurations; footprint images are theirs.
    np.testing.assert_allclose(arrays["arm_q"][0], preset("folded"))
    for q, image in zip(arrays["arm_q"], arrays["footprints"], strict=True):
        assert robot.is_valid(q)
        np.testing.assert_array_equal(image, robot.footprint(q).image(0.1, 50, pc.footprint_raster))
    half = 2.5 - config.pose_margin_m
    assert np.all(np.abs(arrays["pose"][:, :2]) <= half + 1e-9)
    # 80% of each (window, arm) group lies in the band.
    assert arrays["in_band"].mean() == pytest.approx(16 / 20)
    lo, hi = sorted(pc.distance_of(np.array(config.band)))
    banded = arrays["distance"][arrays["in_band"]]
    assert np.all((banded >= lo) & (banded <= hi))
    # Labels are the exact distances on the map the shard names (regenerated from its seed).
    source, kind, name = str(arrays["map_ids"][0]).split(":")
    assert source == "generated" and name.startswith(kind)
    grid = generate_map(int(name.split("-")[1]), MapGeneratorConfig(kind=kind))
    window = arrays["window_index"] == 0
    centre = arrays["window_centers"][0]
    np.testing.assert_array_equal(arrays["windows"][0], grid.window(centre, 50).blocked)
    labeller = WholeBodyDistance(robot, grid)
    for k in np.flatnonzero(window)[:10]:
        pose = arrays["pose"][k] + [*centre, 0.0]
        q = arrays["arm_q"][arrays["arm_index"][k]]
        assert labeller.distance([pose], q).distance[0] == pytest.approx(
            arrays["distance"][k], abs=1e-9
        )


def test_evaluation_maps_can_not_be_training_maps(reference):
    from npfield_wb.learning.dataset import TRAINING_MAP_SEEDS
    from npfield_wb.learning.evaluation import UNSEEN_MAP_SEEDS, default_eval_maps

    # Training draws its seeds below TRAINING_MAP_SEEDS (the shards name them); evaluation
    # starts at it.
    assert UNSEEN_MAP_SEEDS >= TRAINING_MAP_SEEDS
    seeds = []
    for index in range(5):
        names = read_npz(reference / shard_name(index))["map_ids"]
        seeds += [int(str(name).rsplit("-", 1)[1]) for name in names]
    assert seeds and all(0 <= seed < TRAINING_MAP_SEEDS for seed in seeds)
    evaluation = [int(grid.name.rsplit("-", 1)[1]) for grid in default_eval_maps(8)]
    assert min(evaluation) >= TRAINING_MAP_SEEDS


def _slice_of(grid, centre, size):
    """The map's cells under a `size`-cell window centred at `centre`, blocked beyond its
    edge; None where the window's cells are not the map's cells."""
    corner = (np.asarray(centre) - np.asarray(grid.origin)) / grid.resolution - size / 2
    if not np.allclose(corner, np.round(corner), atol=1e-6):
        return None
    col, row = np.round(corner).astype(int) + size
    padded = np.pad(grid.blocked, size, constant_values=True)
    return padded[row : row + size, col : col + size]


def test_every_training_window_is_a_slice_of_its_map(reference):
    # Placed as at run time (`OccupancyGrid.aligned_center`), so thin walls are neither
    # dropped nor doubled by cells sampled on their borders.
    checked = 0
    for index in range(5):
        arrays = read_npz(reference / shard_name(index))
        for w, window in enumerate(arrays["windows"]):
            _, kind, name = str(arrays["map_ids"][arrays["window_map"][w]]).split(":")
            grid = generate_map(int(name.split("-")[1]), MapGeneratorConfig(kind=kind))
            piece = _slice_of(grid, arrays["window_centers"][w], 50)
            assert piece is not None and np.array_equal(window, piece), (index, w)
            checked += 1
    assert checked == 10


def test_every_sampled_footprint_lies_inside_its_window(robot, reference):
    # So a label depends only on obstacles the window shows (the outstretched arm reaches
    # 1.26 m from the base origin, in a 5 m window).
    import shapely
    import shapely.affinity

    window = shapely.box(-2.5, -2.5, 2.5, 2.5)
    for index in range(5):
        arrays = read_npz(reference / shard_name(index))
        polygons = [robot.footprint(q).polygon for q in arrays["arm_q"]]
        for (x, y, theta), a in zip(arrays["pose"], arrays["arm_index"], strict=True):
            c, s = np.cos(theta), np.sin(theta)
            placed = shapely.affinity.affine_transform(polygons[a], [c, -s, s, c, x, y])
            assert window.contains(placed), (index, x, y, theta)


def test_without_the_fixes_windows_miss_their_slices_and_footprints_their_windows(robot, tmp_path):
    # The ablation's switches give back the old data path, whose defects the two tests above
    # would catch.
    import shapely
    import shapely.affinity

    old = DatasetConfig(**{**SMALL, "shards": 2}, align_windows=False, footprints_in_window=False)
    generate_dataset(old, tmp_path, workers=1)
    off_grid = outside = 0
    window = shapely.box(-2.5, -2.5, 2.5, 2.5)
    for index in range(2):
        arrays = read_npz(tmp_path / shard_name(index))
        for w, centre in enumerate(arrays["window_centers"]):
            _, kind, name = str(arrays["map_ids"][arrays["window_map"][w]]).split(":")
            grid = generate_map(int(name.split("-")[1]), MapGeneratorConfig(kind=kind))
            off_grid += _slice_of(grid, centre, 50) is None
        polygons = [robot.footprint(q).polygon for q in arrays["arm_q"]]
        for (x, y, theta), a in zip(arrays["pose"], arrays["arm_index"], strict=True):
            c, s = np.cos(theta), np.sin(theta)
            placed = shapely.affinity.affine_transform(polygons[a], [c, -s, s, c, x, y])
            outside += not window.contains(placed)
    assert off_grid > 0 and outside > 0


def test_a_malformed_manifest_is_named_not_a_traceback(tmp_path):
    from npfield_wb import InputError

    cases = {
        b"[1, 2]": "not a JSON object",
        b"{}": "dataset format None",
        b'{"format_version": 99}': "dataset format 99, this library reads format 1",
        b'{"format_version": 1}': "not a valid dataset manifest (no 'config')",
        b"\xff\xfe": "not UTF-8 text",
    }
    for text, needle in cases.items():
        (tmp_path / "manifest.json").write_bytes(text)
        with pytest.raises(InputError, match=re.escape(needle)):
            inspect_dataset(tmp_path)


def test_a_bad_dataset_config_or_map_file_is_refused_before_the_manifest_is_written(tmp_path):
    from npfield_wb import InputError

    for size in (0.0, float("nan"), 1e9):
        with pytest.raises(InputError, match="generated map"):
            DatasetConfig(**{**SMALL, "map_size_m": size})
    bad = tmp_path / "bad.map"
    bad.write_text("x\n")
    config = DatasetConfig(**{**SMALL, "map_kinds": (), "map_files": (str(bad),)})
    with pytest.raises(InputError, match=r"bad\.map:1"):
        generate_dataset(config, tmp_path / "ds")
    assert not (tmp_path / "ds" / "manifest.json").exists()  # so the folder takes a new run


def test_resuming_with_fewer_shards_is_refused(reference, tmp_path):
    from npfield_wb import InputError

    folder = tmp_path / "copy"
    shutil.copytree(reference, folder)
    with pytest.raises(InputError, match="holds a dataset of 5 shards; resuming it with 2"):
        generate_dataset(DatasetConfig(**{**SMALL, "shards": 2}), folder, resume=True)
    assert inspect_dataset(folder)["samples"] == 5 * 2 * 2 * 20
