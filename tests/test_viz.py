"""Meshcat scene, playback, HTML export in a real browser, figures and the clearance report."""

import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

from npfield_wb.control.arm_schedule import ArmSchedule
from npfield_wb.footprint import preset
from npfield_wb.maps import OccupancyGrid
from npfield_wb.maps.load import save_numpy_map
from npfield_wb.mpc.grid_provider import GridPotentialProvider
from npfield_wb.sim.clearance import clearance_by_part, clearance_report, whole_body_clearance
from npfield_wb.sim.closed_loop import LoopConfig, run_closed_loop
from npfield_wb.sim.run_files import read_trajectory, write_run
from npfield_wb.viz.figures import plot_clearance
from npfield_wb.viz.meshcat_scene import ROOT, RobotScene, obstacle_mesh
from npfield_wb.viz.robot_visuals import link_transforms, load_link_visuals
from npfield_wb.viz.run_view import export_html, start_visualizer, stop_visualizer

HUSKY_YELLOW = np.array([254, 189, 0])


def _room():
    blocked = np.zeros((50, 70), dtype=bool)
    blocked[[0, -1], :] = blocked[:, [0, -1]] = True
    blocked[20:50, 30:36] = True  # a wall from the top, the robot goes round its end
    return OccupancyGrid(blocked, 0.1, (0.0, 0.0), name="room")


@pytest.fixture(scope="module")
def run_dir(robot, tmp_path_factory):
    folder = tmp_path_factory.mktemp("run")
    grid = _room()
    save_numpy_map(grid, folder / "room.npz")
    schedule = ArmSchedule(np.array([0.0, 2.0]), np.array([preset("folded"), preset("side")]))
    provider = GridPotentialProvider(robot, grid, schedule.configurations)
    run = run_closed_loop(
        grid,
        robot,
        provider,
        (1.2, 3.5, 0.0),
        (5.8, 3.5, 0.0),
        schedule,
        loop=LoopConfig(time_limit_s=25),
    )
    meta = {"map": {"file": str(folder / "room.npz"), "resolution": 0.1}}
    write_run(folder, run, meta)
    return folder


def test_obstacles_are_extruded_merged_rectangles():
    grid = _room()
    vertices, faces = obstacle_mesh(grid, 0.5)
    assert len(vertices) % 8 == 0 and len(faces) == len(vertices) // 8 * 12
    # Few boxes for hundreds of cells, covering exactly the blocked cells' area.
    boxes = vertices.reshape(-1, 8, 3)
    area = np.prod(boxes.max(axis=1)[:, :2] - boxes.min(axis=1)[:, :2], axis=1).sum()
    assert len(boxes) <= 8 < grid.blocked.sum()
    assert area == pytest.approx(grid.blocked.sum() * 0.01)
    assert vertices[:, 2].min() == 0.0 and vertices[:, 2].max() == pytest.approx(0.5)


def test_link_transforms_follow_the_base_pose_and_the_arm(robot):
    visuals = load_link_visuals(robot)
    links = {v.link for v in visuals}
    assert "base_link" in links and "ur5_wrist_3_link" in links
    # Husky yellow on the chassis, from the URDF's material.
    chassis = [v for v in visuals if v.link == "base_link"]
    assert np.allclose(chassis[0].rgba[:3], HUSKY_YELLOW / 255, atol=0.01)
    q = preset("outstretched")
    at_origin = link_transforms(robot, ["ur5_wrist_3_link"], (0.0, 0.0, 0.0), q)
    moved = link_transforms(robot, ["ur5_wrist_3_link"], (2.0, 1.0, np.pi / 2), q)
    p0, p1 = at_origin["ur5_wrist_3_link"][:3, 3], moved["ur5_wrist_3_link"][:3, 3]
    # Outstretched, the wrist is far ahead of the base; turned by 90 degrees, it is to the left.
    assert p0[0] > 1.0 and abs(p0[1]) < 0.2
    np.testing.assert_allclose(p1, [2.0 - p0[1], 1.0 + p0[0], p0[2]], atol=1e-9)


def test_playback_has_a_frame_per_step_with_the_arm_moving(robot, run_dir):
    trajectory = read_trajectory(run_dir)
    poses = np.column_stack([trajectory["x"], trajectory["y"], trajectory["theta"]])
    arm = np.column_stack([trajectory[f"q{k}"] for k in range(1, 7)])
    vis = start_visualizer()
    try:
        scene = RobotScene(vis, robot, _room(), origin=poses[0, :2])
        animation = scene.animation(poses, arm)
    finally:
        stop_visualizer(vis)
    clip = animation.clips[vis[ROOT]["robot/ur5_forearm_link"].path]
    track = clip.tracks["position"]
    assert track.frames == list(range(len(poses)))
    expected = [
        link_transforms(robot, ["ur5_forearm_link"], poses[k], arm[k])["ur5_forearm_link"]
        for k in (0, len(poses) - 1)
    ]
    np.testing.assert_allclose(track.values[0], expected[0][:3, 3], atol=1e-6)
    np.testing.assert_allclose(track.values[-1], expected[1][:3, 3], atol=1e-6)
    # Two arm configurations: two footprints, one shown at a time.
    assert len(scene._footprints) == 2


def test_clearance_report_parts_add_up_to_the_whole_body(robot, run_dir):
    trajectory = read_trajectory(run_dir)
    report = clearance_report(robot, _room(), trajectory)
    assert "base" in report["parts"] and "ur5_forearm_link" in report["parts"]
    parts = np.array(list(report["parts"].values()))
    states = np.column_stack(
        [trajectory["x"], trajectory["y"], trajectory["v"], trajectory["theta"]]
    )
    arm = np.column_stack([trajectory[f"q{k}"] for k in range(1, 7)])
    whole = whole_body_clearance(robot, _room(), states, arm).distance
    np.testing.assert_allclose(parts.min(axis=0), whole, atol=1e-9)
    np.testing.assert_allclose(whole, trajectory["clearance_m"], atol=1e-6)
    # Once the arm is out to the side, an arm link is closer to the wall than the base is.
    side = np.all(np.abs(arm - preset("side")) < 1e-6, axis=1)
    assert side.sum() > 10
    base = np.array(report["parts"]["base"])
    assert np.any(parts.min(axis=0)[side] < base[side] - 0.05)


def test_clearance_by_part_sees_the_arm_inside_an_obstacle(robot):
    blocked = np.zeros((40, 40), dtype=bool)
    blocked[:, 28:] = True  # a wall 0.8 m ahead of a base at x = 2
    grid = OccupancyGrid(blocked, 0.1)
    states = np.array([[2.0, 2.0, 0.0, 0.0]])
    parts = clearance_by_part(robot, grid, states, preset("outstretched")[None])
    assert parts["base"][0] > 0.2
    assert min(parts["ur5_wrist_3_link"][0], parts["ur5_ee_link"][0]) < 0


def test_clearance_plot_is_written(robot, run_dir, tmp_path):
    report = clearance_report(robot, _room(), read_trajectory(run_dir))
    path = plot_clearance(report, tmp_path / "clearance.png")
    image = np.asarray(Image.open(path).convert("RGB"))
    assert image.shape[0] > 200 and (image < 250).any()


def _chromium():
    return shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(
    _chromium() is None,
    reason="Debian's chromium is not installed (make test installs it where apt can)",
)
def test_exported_html_shows_the_robot_in_a_real_browser(robot, run_dir, tmp_path):
    html = export_html(run_dir, tmp_path / "scene.html", robot)
    page = html.read_text()
    assert "<html" in page.lower() and len(page) > 100_000
    shot = tmp_path / "shot.png"
    flags = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--enable-unsafe-swiftshader",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        f"--user-data-dir={tmp_path / 'profile'}",
        "--window-size=800,600",
        "--virtual-time-budget=8000",
        f"--screenshot={shot}",
    ]
    subprocess.run(
        [_chromium(), *flags, html.as_uri()], capture_output=True, timeout=120, check=False
    )
    pixels = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    r, gr, b = pixels[..., 0], pixels[..., 1], pixels[..., 2]
    # Husky yellow under the scene's lights: strong red, less green, next to no blue.
    yellow = (r > 150) & (gr > 90) & (gr < r - 20) & (b < 60)
    # The chassis is drawn (thousands of yellow pixels), and the page is not a blank canvas.
    assert yellow.sum() > 2000, yellow.sum()
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50


def test_live_view_prints_the_url_and_stops_cleanly(run_dir):
    import json
    import sys
    import urllib.request

    def servers():
        found = subprocess.run(["pgrep", "-f", "meshcat.servers.zmqserver"], capture_output=True)
        return set(found.stdout.split())

    before = servers()
    proc = subprocess.Popen(
        [sys.executable, "-m", "npfield_wb", "view", str(run_dir), "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        url = json.loads(line)["url"]
        assert url.startswith("http://127.0.0.1:")
        # The server answers with Meshcat's page while the command runs.
        with urllib.request.urlopen(url, timeout=10) as page:
            assert b"meshcat" in page.read().lower()
    finally:
        proc.terminate()
        proc.wait(timeout=20)
    # Its Meshcat server went with it.
    assert servers() <= before


def test_a_run_that_replanned_keeps_and_draws_every_plan_it_followed(robot, tmp_path):
    # Replanning every second: every plan is kept with where it started, the first at the
    # run's start, and the picture draws them.
    from npfield_wb.viz.run_outputs import write_run_outputs

    grid = _room()
    q = preset("folded")
    provider = GridPotentialProvider(robot, grid, q[None])
    start = (1.2, 3.5, 0.0)
    loop = LoopConfig(time_limit_s=25, replan_period_s=1.0)
    run = run_closed_loop(
        grid, robot, provider, start, (5.8, 3.5, 0.0), ArmSchedule.constant(q), loop=loop
    )
    assert run.success and run.replans >= 3
    assert 2 <= len(run.plans) <= run.replans + 1
    assert np.allclose(run.plans[0]["pose"], start)
    times = [p["time_s"] for p in run.plans]
    assert times == sorted(times) and times[0] == 0.0
    for plan in run.plans:
        points = np.asarray(plan["points"])
        assert np.hypot(*(points[0] - plan["pose"][:2])) < 0.05
    assert np.array_equal(run.plans[-1]["points"], run.global_path)
    files = write_run_outputs(tmp_path, run, {}, robot, grid)
    assert Image.open(files["png"]).size[0] > 300
