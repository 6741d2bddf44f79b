"""Map loaders (each format written by the test), frames, windows, rectangles, generator."""

import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from npfield_wb import InputError
from npfield_wb.maps import (
    MapGeneratorConfig,
    OccupancyGrid,
    generate_map,
    load_map,
    load_movingai_scenarios,
    merge_rectangles,
)
from npfield_wb.maps.generate import MAP_KINDS
from npfield_wb.maps.load import save_numpy_map
from npfield_wb.maps.map_server import occupancy_from_pixels

SHARED_MAPS = Path(__file__).resolve().parents[1].parent / "shared" / "maps"


def write_movingai(path, rows, height=None, width=None, kind="octile"):
    height = len(rows) if height is None else height
    width = len(rows[0]) if width is None else width
    path.write_text(f"type {kind}\nheight {height}\nwidth {width}\nmap\n" + "\n".join(rows) + "\n")
    return path


def test_movingai_frame_convention(tmp_path):
    # Printed top row first: the '@' at printed row 0, column 3 is the top-right cell.
    path = write_movingai(tmp_path / "m.map", ["...@", "G...", "T..."])
    grid = load_map(path, resolution=0.5)
    assert grid.shape == (3, 4) and grid.resolution == 0.5
    assert grid.blocked[2, 3] and grid.blocked[0, 0]  # top-right '@', bottom-left 'T'
    assert not grid.blocked[1, 0]  # 'G' is free
    # Centre of MovingAI cell (row 0, col 3): x = 3.5 * res, y = (H - 0 - 0.5) * res.
    assert grid.is_blocked_at(np.array([3.5 * 0.5, 2.5 * 0.5]))
    assert grid.counts() == {"occupied": 2, "free": 10, "unknown": 0}


@pytest.mark.parametrize(
    "text,needle",
    [
        ("type octile\nheight 2\nwidth 3\nmap\n...\n..\n", "2 characters"),
        ("type octile\nheight 3\nwidth 2\nmap\n..\n..\n", "height 3, found 2"),
        ("typ octile\nheight 2\nwidth 2\nmap\n..\n..\n", "'type <value>'"),
        ("type octile\nheight x\nwidth 2\nmap\n..\n..\n", "integers"),
        ("type octile\nheight 2\nwidth 2\n..\n..\n", "'map'"),
    ],
)
def test_malformed_movingai_names_file_and_problem(tmp_path, text, needle):
    path = tmp_path / "bad.map"
    path.write_text(text)
    with pytest.raises(InputError, match=r"bad\.map") as info:
        load_map(path)
    assert needle in str(info.value)


def test_movingai_scenarios(tmp_path):
    path = tmp_path / "m.map.scen"
    path.write_text("version 1\n0\tm.map\t4\t3\t0\t2\t3\t0\t3.41421356\n")
    (scenario,) = load_movingai_scenarios(path)
    assert scenario.start == (0, 2) and scenario.goal == (3, 0)
    start, goal = scenario.world(0.5)
    np.testing.assert_allclose(start, [0.25, 0.25])  # bottom-left cell
    np.testing.assert_allclose(goal, [1.75, 1.25])  # top-right cell
    bad = tmp_path / "bad.scen"
    bad.write_text("version 1\n0\tm.map\t4\t3\t0\t2\n")
    with pytest.raises(InputError, match=r"bad\.scen:2"):
        load_movingai_scenarios(bad)


def write_map_server(tmp_path, pixels, **keys):
    image = tmp_path / "map.png"
    Image.fromarray(np.asarray(pixels, dtype=np.uint8)).save(image)
    meta = {"image": "map.png", "resolution": 0.05, "origin": [1.0, 2.0, 0.0], **keys}
    text = "\n".join(f"{k}: {v}" for k, v in meta.items())
    path = tmp_path / "map.yaml"
    path.write_text(text + "\n")
    return path


def test_nav2_trinary_thresholds_exactly():
    occ, free = 0.65, 0.196
    # p = (255 - v) / 255: v = 89.25 gives p = 0.65 exactly (occupied, >=); choose integers
    # on each side and the threshold values themselves via floats.
    shade = np.array(
        [[255 * (1 - occ), 255 * (1 - free), 255 * (1 - occ) + 1, 255 * (1 - free) - 1]]
    )
    occupied, unknown = occupancy_from_pixels(shade, False, occ, free)
    assert occupied.tolist() == [[True, False, False, False]]
    assert unknown.tolist() == [[False, False, True, True]]
    # negate: p = v / 255
    occupied, unknown = occupancy_from_pixels(
        np.array([[255 * occ, 255 * free, 128]]), True, occ, free
    )
    assert occupied.tolist() == [[True, False, False]]
    assert unknown.tolist() == [[False, False, True]]


def test_map_server_rgb_flip_origin_and_unknown(tmp_path):
    # 2 x 3 RGB image: top row black (occupied), bottom row: white, grey (unknown), white.
    pixels = np.array(
        [[[0, 0, 0], [0, 0, 0], [0, 0, 0]], [[255, 255, 255], [200, 180, 160], [254, 254, 254]]]
    )
    path = write_map_server(tmp_path, pixels, negate=0, occupied_thresh=0.65, free_thresh=0.196)
    grid = load_map(path)
    assert grid.origin == (1.0, 2.0) and grid.resolution == 0.05
    assert grid.occupied[1].all() and not grid.occupied[0].any()  # flipped: top row is row 1
    # mean(200, 180, 160) = 180 -> p = 0.294: unknown
    assert grid.unknown[0].tolist() == [False, True, False]
    assert grid.blocked[0, 1]  # unknown counts as an obstacle by default
    assert not load_map(path, unknown_is_obstacle=False).blocked[0, 1]
    assert grid.counts() == {"occupied": 3, "free": 2, "unknown": 1}
    assert grid.is_blocked_at(np.array([1.0 + 0.025, 2.0 + 0.075]))  # row 1, col 0


@pytest.mark.parametrize(
    "change,needle",
    [
        ({"image": "missing.png"}, "not found"),
        ({"resolution": "fine"}, "resolution"),
        ({"resolution": -1}, "positive"),
        ({"origin": "[0, 0]"}, "origin"),
        ({"mode": "fancy"}, "mode"),
        ({"colour": 3}, "unknown key 'colour'"),
        ({"free_thresh": 0.9}, "free_thresh <= occupied_thresh"),
        ({"origin": "[0, 0, .nan]"}, "'origin' must be a finite number, got nan"),
    ],
)
def test_malformed_map_server_names_file_and_key(tmp_path, change, needle):
    path = write_map_server(tmp_path, np.zeros((2, 2)))
    text = path.read_text()
    for key, value in change.items():
        lines = [ln for ln in text.splitlines() if not ln.startswith(f"{key}:")]
        text = "\n".join([*lines, f"{key}: {value}"]) + "\n"
    path.write_text(text)
    with pytest.raises(InputError, match=r"map\.yaml") as info:
        load_map(path)
    assert needle in str(info.value)


def test_map_server_missing_key_and_bad_yaml(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text("image: m.png\nresolution: 0.05\n")
    with pytest.raises(InputError, match="missing key 'origin'"):
        load_map(path)
    path.write_text("image: [unclosed\n")
    with pytest.raises(InputError, match="not valid YAML"):
        load_map(path)


def test_numpy_maps_round_trip(tmp_path):
    array = np.zeros((4, 5), dtype=np.uint8)
    array[1, 2] = 1
    np.save(tmp_path / "a.npy", array)
    grid = load_map(tmp_path / "a.npy", resolution=0.2)
    assert grid.blocked[1, 2] and grid.blocked.sum() == 1 and grid.resolution == 0.2
    saved = save_numpy_map(OccupancyGrid(array, 0.25, (3.0, -1.0)), tmp_path / "b.npz")
    again = load_map(saved)
    assert again.resolution == 0.25 and again.origin == (3.0, -1.0)
    np.testing.assert_array_equal(again.blocked, array != 0)
    np.save(tmp_path / "c.npy", np.zeros(3))
    with pytest.raises(InputError, match="2D"):
        load_map(tmp_path / "c.npy")
    np.save(tmp_path / "nan.npy", np.full((3, 3), np.nan))
    with pytest.raises(InputError, match="NaN or infinite cells"):
        load_map(tmp_path / "nan.npy")
    np.save(tmp_path / "text.npy", np.array([["a", "b"], ["c", "d"]]))
    with pytest.raises(InputError, match="must hold numbers"):
        load_map(tmp_path / "text.npy")
    np.savez(tmp_path / "d.npz", occupied=array, resolution="abc")
    with pytest.raises(InputError, match="'resolution' and 'origin' must be numbers"):
        load_map(tmp_path / "d.npz")


def test_map_files_a_new_user_may_give(tmp_path):
    # Before: a UnicodeEncodeError, a UnicodeDecodeError, a map of scale 0.1 m, "[Errno 21]",
    # 120 occupied cells for an all-white 1-bit picture, and "must be a number, got '5e-2'".
    (tmp_path / "euro.map").write_text("type octile\nheight 1\nwidth 3\nmap\n.\u20acG\n")
    grid = load_map(tmp_path / "euro.map")
    assert grid.blocked.tolist() == [[False, True, False]]  # any other character blocks
    (tmp_path / "binary.yaml").write_bytes(b"\xff\xfe")
    with pytest.raises(InputError, match="not a YAML text file"):
        load_map(tmp_path / "binary.yaml")
    np.savez(tmp_path / "res0.npz", occupied=np.zeros((2, 2)), resolution=0.0)
    with pytest.raises(InputError, match=r"'resolution' must be a positive number, got 0\.0"):
        load_map(tmp_path / "res0.npz")
    (tmp_path / "folder.map").mkdir()
    with pytest.raises(InputError, match="is a directory, not a map file"):
        load_map(tmp_path / "folder.map")
    Image.fromarray(np.ones((2, 3), dtype=bool)).save(tmp_path / "map.png")
    (tmp_path / "map.yaml").write_text("image: map.png\nresolution: 5e-2\norigin: [0, 0, 0]\n")
    grid = load_map(tmp_path / "map.yaml")
    assert grid.resolution == 0.05 and grid.counts() == {"occupied": 0, "free": 6, "unknown": 0}


def test_a_window_that_would_sample_too_many_points_is_refused():
    grid = OccupancyGrid(np.zeros((50, 50), dtype=bool), 1e-6)
    with pytest.raises(InputError, match=r"samples 2\.5e\+13 points"):
        grid.window((0.0, 0.0), 50, 0.1)  # before: 182 TiB asked of the allocator


def test_unknown_format_and_missing_file(tmp_path):
    with pytest.raises(InputError, match="unknown map format"):
        load_map(tmp_path / "x.bmp")
    with pytest.raises(InputError, match="no such map file"):
        load_map(tmp_path / "x.map")


def test_window_same_resolution_is_a_crop():
    rng = np.random.default_rng(0)
    grid = OccupancyGrid(rng.random((40, 60)) < 0.3, 0.1, (2.0, 3.0))
    window = grid.window((2.0 + 3.0, 3.0 + 2.0), 10)  # centre on a cell corner
    np.testing.assert_array_equal(window.blocked, grid.blocked[15:25, 25:35])
    assert window.origin == pytest.approx((4.5, 4.5))


def test_window_downsampling_keeps_thin_obstacles_and_outside_is_blocked():
    occupied = np.zeros((100, 100), dtype=bool)
    occupied[:, 50] = True  # a 2 cm wall
    grid = OccupancyGrid(occupied, 0.02)
    window = grid.window((1.0, 1.0), 10, resolution=0.1)
    assert window.blocked[:, 5].all() and window.blocked.sum() == 10
    edge = grid.window((0.0, 1.0), 10, resolution=0.1)  # half the window is off the map
    assert edge.blocked[:, :5].all()
    assert not grid.window((0.0, 1.0), 10, 0.1, outside_is_obstacle=False).blocked[:, :5].any()


def test_a_window_that_continues_walls_shows_a_walled_side_outward_and_open_ones_free():
    occupied = np.zeros((6, 8), dtype=bool)
    occupied[2, 0] = True  # an obstacle on the left edge, which is open
    occupied[:, -1] = True  # a wall along the right edge
    grid = OccupancyGrid(occupied, 0.1)
    window = grid.window((0.4, 0.3), 14, continue_walls=True).blocked  # 3 cells beyond each side
    # Window rows 0-3 lie below the map, 10-13 above; columns 0-2 left of it, 11-13 right.
    np.testing.assert_array_equal(window[4:10, 3:11], occupied)
    assert window[:, 11:].all()  # the wall continues right, beside the map and at its corners
    assert not window[:, :11][np.r_[0:4, 10:14]].any()  # open below and above
    assert not window[4:10, :3].any()  # open left, the edge's obstacle not continued
    closed = grid.closed(1)
    for centre in ((0.0, 0.0), (0.4, 0.3), (0.9, 0.7)):
        np.testing.assert_array_equal(
            closed.window(centre, 14, continue_walls=True).blocked,
            closed.window(centre, 14).blocked,  # a closed map: obstacles beyond, as before
        )


def test_window_upsampling_takes_the_nearest_cell():
    occupied = np.zeros((4, 4), dtype=bool)
    occupied[2, 1] = True
    grid = OccupancyGrid(occupied, 0.1)
    window = grid.window((0.2, 0.2), 20, resolution=0.02)
    expected = np.kron(occupied, np.ones((5, 5), dtype=bool))
    np.testing.assert_array_equal(window.blocked, expected)


def random_grid(rng, shape, occupied: float, unknown: float, name: str) -> OccupancyGrid:
    """A 10 cm map at (1, -2) m with random occupied and unknown cells (those shares)."""
    return OccupancyGrid(
        rng.random(shape) < occupied, 0.1, (1.0, -2.0), rng.random(shape) < unknown, name=name
    )


def test_refined_grid_keeps_every_obstacle_and_unknown_cell():
    rng = np.random.default_rng(3)
    grid = random_grid(rng, (7, 9), 0.3, 0.2, "m")
    fine = grid.refined(5)
    assert fine.shape == (35, 45) and fine.resolution == pytest.approx(0.02)
    assert fine.origin == grid.origin and fine.name == "m"
    points = rng.uniform([1.0, -2.0], [1.9, -1.3], (500, 2))
    np.testing.assert_array_equal(fine.is_blocked_at(points), grid.is_blocked_at(points))
    assert fine.counts()["unknown"] == 25 * grid.counts()["unknown"]
    assert grid.refined(1).blocked.tolist() == grid.blocked.tolist()
    for factor in (0, 2.5, -1):
        with pytest.raises(InputError, match="refinement factor"):
            grid.refined(factor)


def test_a_cropped_map_keeps_its_cells_and_walls_only_where_it_is_cut():
    rng = np.random.default_rng(5)
    grid = random_grid(rng, (12, 15), 0.2, 0.1, "open")
    x0, y0, x1, y1 = grid.extent
    # Cut on the left and at the top; the bottom and the right are the map's own edges.
    crop = grid.cropped((x0 + 0.35, y0 - 5.0), (x1 + 5.0, y1 - 0.45), wall_cuts=True)
    assert crop.shape == (8, 12)
    assert crop.origin == pytest.approx((x0 + 0.3, y0))
    inner = rng.uniform((x0 + 0.45, y0), (x1, y1 - 0.5), (400, 2))
    np.testing.assert_array_equal(crop.is_blocked_at(inner), grid.is_blocked_at(inner))
    assert crop.blocked[:, 0].all() and crop.blocked[-1, :].all()
    np.testing.assert_array_equal(crop.blocked[:-1, -1], grid.blocked[:7, -1])
    np.testing.assert_array_equal(crop.blocked[0, 1:], grid.blocked[0, 4:])
    plain = grid.cropped((x0 + 0.35, y0 - 5.0), (x1 + 5.0, y1 - 0.45))
    np.testing.assert_array_equal(plain.blocked, grid.blocked[:8, 3:])
    with pytest.raises(InputError, match="holds no cell"):
        grid.cropped((x1, y1), (x0, y0))


def test_a_closed_map_is_what_its_windows_show():
    rng = np.random.default_rng(4)
    grid = random_grid(rng, (12, 15), 0.2, 0.1, "open")
    closed = grid.closed(5)
    assert closed.shape == (22, 25) and closed.name == "open"
    assert closed.origin == pytest.approx((0.5, -2.5))
    # Inside, every point keeps its cell; beyond the edge, the frame is blocked.
    inside = rng.uniform([1.0, -2.0], [2.5, -0.8], (400, 2))
    np.testing.assert_array_equal(closed.is_blocked_at(inside), grid.is_blocked_at(inside))
    assert closed.counts()["unknown"] == grid.counts()["unknown"]
    frame = closed.blocked.copy()
    frame[5:-5, 5:-5] = False
    assert frame.sum() == 22 * 25 - 12 * 15 and closed.blocked[frame].all()
    # A window reaching past the edge shows what it showed on the open map.
    for center in ((1.0, -2.0), (2.4, -1.0), (1.7, -1.4)):
        np.testing.assert_array_equal(
            closed.window(center, 10).blocked, grid.window(center, 10).blocked
        )
    assert grid.closed(0).blocked.tolist() == grid.blocked.tolist()
    with pytest.raises(InputError, match="frame"):
        grid.closed(-1)
    # A free frame: what a window shows beyond an open edge, and the same cells inside.
    free = grid.framed(5)
    assert free.origin == closed.origin and not free.blocked[frame].any()
    np.testing.assert_array_equal(free.is_blocked_at(inside), grid.is_blocked_at(inside))
    for center in ((1.0, -2.0), (2.4, -1.0), (1.7, -1.4)):
        np.testing.assert_array_equal(
            free.window(center, 10).blocked,
            grid.window(center, 10, outside_is_obstacle=False).blocked,
        )


def test_merge_rectangles_covers_exactly_once():
    rng = np.random.default_rng(1)
    for _ in range(20):
        blocked = rng.random((17, 23)) < 0.4
        rects = merge_rectangles(blocked)
        cover = np.zeros(blocked.shape, dtype=int)
        for r0, c0, r1, c1 in rects:
            cover[r0:r1, c0:c1] += 1
        np.testing.assert_array_equal(cover, blocked.astype(int))
    block = np.zeros((10, 10), dtype=bool)
    block[2:6, 3:9] = True
    assert merge_rectangles(block).tolist() == [[2, 3, 6, 9]]


@pytest.mark.parametrize("kind", MAP_KINDS)
def test_generator_is_seeded_closed_and_has_narrow_passages(kind):
    config = MapGeneratorConfig(kind=kind)
    a, b, c = generate_map(5, config), generate_map(5, config), generate_map(6, config)
    np.testing.assert_array_equal(a.blocked, b.blocked)
    assert not np.array_equal(a.blocked, c.blocked)
    assert a.blocked[0].all() and a.blocked[-1].all() and a.blocked[:, 0].all()
    assert 0.05 < a.blocked.mean() < 0.6


def _oblique_share(blocked: np.ndarray) -> float:
    """Share of a map's edge strength (of the image blurred over 5 x 5 cells) whose direction
    lies more than 15 degrees from both axes: near 0 for axis-aligned walls, whose pixel
    staircases a blur does not turn."""
    kernel = np.ones(5) / 5
    image = blocked.astype(float)
    for axis in (0, 1):
        image = np.apply_along_axis(lambda v: np.convolve(v, kernel, mode="same"), axis, image)
    gy, gx = np.gradient(image[3:-3, 3:-3])
    strength = np.hypot(gx, gy)
    angle = np.degrees(np.arctan2(np.abs(gy), np.abs(gx)))  # 0..90
    oblique = (angle > 15) & (angle < 75)
    return float(strength[oblique].sum() / strength.sum())


def _thin_cells(blocked: np.ndarray) -> int:
    """Blocked cells with free cells on both sides along a row or a column."""
    inner = blocked[1:-1, 1:-1]
    across = ~blocked[1:-1, :-2] & ~blocked[1:-1, 2:]
    along = ~blocked[:-2, 1:-1] & ~blocked[2:, 1:-1]
    return int(np.sum(inner & (across | along)))


def test_the_generator_draws_diagonal_curved_and_one_cell_walls():
    # Over 6 seeds: every map of the new kinds has a larger share of oblique edges than any
    # axis-aligned one (whose corners alone give it some), and cluttered maps have one-cell
    # walls, as real maps do and the axis-aligned kinds do not.
    def maps(kind):
        return [generate_map(seed, MapGeneratorConfig(kind=kind)).blocked for seed in range(6)]

    straight = [_oblique_share(m) for kind in ("city", "corridors") for m in maps(kind)]
    turned = [_oblique_share(m) for kind in ("rotated", "cluttered") for m in maps(kind)]
    assert min(turned) > max(straight) + 0.1
    assert all(_thin_cells(m) == 0 for m in maps("corridors"))
    assert all(_thin_cells(m) > 100 for m in maps("cluttered"))


def test_generator_refuses_unknown_kind():
    with pytest.raises(InputError, match="unknown map kind"):
        MapGeneratorConfig(kind="forest")


@pytest.mark.parametrize(
    "size,resolution,needle",
    [
        (float("nan"), 0.1, "must be finite"),
        (float("inf"), 0.1, "must be finite"),
        (1e6, 0.1, "would have 1e+14 cells, more than 1e+08"),
        (20.0, 0.0, "resolution must be positive"),
    ],
)
def test_generator_refuses_a_size_it_cannot_make(size, resolution, needle):
    with pytest.raises(InputError, match=re.escape(needle)):
        MapGeneratorConfig(size_m=(size, size), resolution=resolution)


@pytest.mark.skipif(not SHARED_MAPS.is_dir(), reason="../shared/maps is not present")
def test_shared_maps_load_and_crop():
    for path in sorted((SHARED_MAPS / "movingai").glob("*.map")):
        grid = load_map(path)
        assert grid.width == grid.height and grid.width in (256, 512)
        scenarios = load_movingai_scenarios(path.with_name(path.name + ".scen"))
        start, goal = scenarios[0].world(grid.resolution)
        assert not grid.is_blocked_at(start) and not grid.is_blocked_at(goal)
        window = grid.window(start, 50)
        assert window.shape == (50, 50)
        assert not window.is_blocked_at(start)
    slam = load_map(SHARED_MAPS / "slam" / "freiburg.yaml")
    assert slam.shape == (368, 911) and slam.resolution == 0.05
    counts = slam.counts()
    assert counts["occupied"] > 0 and counts["unknown"] > 0 and counts["free"] > counts["occupied"]
    window = slam.window((20.0, 9.0), 50, resolution=0.1)
    assert window.shape == (50, 50) and 0 < window.blocked.mean() < 1


def test_a_grid_refuses_cells_and_settings_that_are_not_numbers():
    # Before: NaN cells and string cells ("0" too) all counted as occupied.
    with pytest.raises(InputError, match="holds NaN or infinite cells"):
        OccupancyGrid(np.full((3, 3), np.nan), 0.1)
    with pytest.raises(InputError, match="must hold numbers"):
        OccupancyGrid(np.full((3, 3), "0"), 0.1)
    with pytest.raises(InputError, match="resolution must be a number and origin two"):
        OccupancyGrid(np.zeros((3, 3)), 0.1, 0.0)  # before: "'float' object is not iterable"
    with pytest.raises(InputError, match="the resolution must be a positive number, got 0"):
        load_map(Path("any.npy"), resolution=0)  # before: 0.1 m, without a word
    assert OccupancyGrid(np.eye(3), 0.1).occupied.sum() == 3
