"""Matplotlib figures written to files (headless: the Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon as PolygonPatch

from npfield_wb.errors import InputError
from npfield_wb.footprint.configurations import PerConfiguration
from npfield_wb.footprint.footprint import Footprint
from npfield_wb.planning.arm_modes import same_arm_pose


def _save(fig, path) -> Path:
    path = Path(path)
    formats = fig.canvas.get_supported_filetypes()
    if path.is_dir() or path.suffix.lstrip(".").lower() not in formats:
        plt.close(fig)
        raise InputError(
            f"{path}: a picture needs a file name ending in one of .{', .'.join(sorted(formats))}"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_footprint(
    footprint: Footprint, path: Path, resolution: float = 0.10, size: int = 50, title: str = ""
) -> Path:
    """Draw a footprint: its image cells, its convex pieces and the outline of their union.

    Args:
        footprint: the footprint to draw.
        path: PNG file to write.
        resolution: metres per image cell.
        size: image cells per side.
        title: figure title.

    Returns:
        `path`.
    """
    image = footprint.image(resolution, size)
    half = size * resolution / 2.0
    fig, ax = plt.subplots(figsize=(5.5, 5.5), dpi=110)
    ax.imshow(
        image, origin="lower", extent=(-half, half, -half, half), cmap="Greys", vmin=0, vmax=2.5
    )
    for ring in footprint.arm_pieces:
        if len(ring) >= 3:
            ax.add_patch(PolygonPatch(ring, closed=True, fc="tab:orange", ec="none", alpha=0.45))
    for ring in footprint.base.pieces:
        ax.add_patch(PolygonPatch(ring, closed=True, fc="gold", ec="none", alpha=0.6))
    for ring in footprint.rings():
        ring = np.asarray(ring)
        ax.plot(ring[:, 0], ring[:, 1], color="tab:red", lw=1.2)
    ax.plot([0, 0.3], [0, 0], color="k", lw=1.5)
    ax.plot(0, 0, "k+", ms=8)
    xmin, ymin, xmax, ymax = footprint.bbox
    pad = 0.15
    ax.set_xlim(min(xmin, -0.6) - pad, max(xmax, 0.6) + pad)
    ax.set_ylim(min(ymin, -0.6) - pad, max(ymax, 0.6) + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, forward)")
    ax.set_ylabel("y (m, left)")
    ax.set_title(title or f"footprint, area {footprint.area_m2:.3f} m$^2$", fontsize=10)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def potential_grids(npfield, labeller, grid, q, footprint_image, center, theta: float, step: float):
    """Learned and exact potential over base positions around `center` at one heading.

    Args:
        npfield: the trained model (`NPField`).
        labeller: an `WholeBodyDistance` of `grid`.
        grid: the map.
        q: `(6,)` arm configuration.
        footprint_image: the model's footprint image of `q`.
        center: `(2,)` world position of the window centre (one window for all poses, as in
            one control step).
        theta: heading of every pose, radians.
        step: spacing of the poses, metres.

    Returns:
        `(xs, ys, learned (ny, nx), exact (ny, nx), window)`.
    """
    window = npfield.window_at(grid, center)
    half = npfield.image_size * npfield.resolution / 2.0 - 0.5
    xs = np.arange(-half, half + 1e-9, step)
    ys = np.arange(-half, half + 1e-9, step)
    px, py = np.meshgrid(xs, ys)
    local = np.column_stack([px.ravel(), py.ravel(), np.full(px.size, theta)])
    bias = npfield.encode(window.blocked[None], footprint_image[None])[0]
    learned, _ = npfield.potential_local(local, bias)
    world = local + [center[0], center[1], 0.0]
    exact = npfield.potential_config.potential(labeller.distance(world, q).distance)
    return xs, ys, learned.reshape(px.shape), exact.reshape(px.shape), window


def plot_potential_comparison(
    npfield,
    labeller,
    grid,
    q,
    footprint_image,
    center,
    path: Path,
    theta: float = 0.0,
    step: float = 0.05,
    title: str = "",
) -> Path:
    """Learned vs exact potential of one window side by side, with their difference.

    Each panel is a heat map over base positions at heading `theta`, over the window's
    obstacles, with the footprint drawn at the window's centre for scale."""
    xs, ys, learned, exact, window = potential_grids(
        npfield, labeller, grid, q, footprint_image, center, theta, step
    )
    vmax = npfield.potential_config.w1 * np.pi
    half = npfield.image_size * npfield.resolution / 2.0
    extent_window = (-half, half, -half, half)
    extent = (xs[0], xs[-1], ys[0], ys[-1])
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6), dpi=100)
    panels = [
        (exact, "exact J_o(d) (Coal)", "magma", 0, vmax),
        (learned, "learned (NPField)", "magma", 0, vmax),
        (learned - exact, "learned - exact", "coolwarm", -vmax / 2, vmax / 2),
    ]
    for ax, (field, name, cmap, lo, hi) in zip(axes, panels, strict=True):
        ax.imshow(window.blocked, origin="lower", extent=extent_window, cmap="Greys", alpha=0.9)
        im = ax.imshow(field, origin="lower", extent=extent, cmap=cmap, vmin=lo, vmax=hi, alpha=0.8)
        for ring in labeller.robot.footprint(q).placed(0.0, 0.0, theta):
            if len(ring) >= 3:
                ax.add_patch(PolygonPatch(ring, closed=True, fc="none", ec="cyan", lw=1.0))
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("x (m, window frame)")
        fig.colorbar(im, ax=ax, shrink=0.8)
    axes[0].set_ylabel("y (m)")
    fig.suptitle(title or f"base heading {np.degrees(theta):.0f} deg", fontsize=11)
    return _save(fig, path)


def plot_run(
    grid,
    trajectory: dict,
    global_path: np.ndarray,
    robot,
    path: Path,
    every: int = 10,
    title: str = "",
    reconfigurations: list[dict] | None = None,
    plans: list[dict] | None = None,
) -> Path:
    """The run plot: map, the global paths it followed, trajectory, footprints along it,
    where it started and where it replanned, and where the arm was stowed and taken back
    (`reconfigurations`, as `Run.reconfigurations`).

    Args:
        grid: the map.
        trajectory: columns of `trajectory.csv` (`x`, `y`, `theta`, `q1..q6`).
        global_path: `(K, 2)` metres.
        robot: the whole-body model (footprints drawn from each step's arm configuration).
        path: PNG file to write.
        every: draw the footprint every this many steps.
        reconfigurations: arm motions of the run: each `pose` is marked, a triangle down
            where the arm left its starting configuration, up where it went back to it.
        plans: every global path the run followed (as `Run.plans`): the earlier ones drawn
            lighter, and the pose of each replan marked; None: `global_path` alone.
    """
    x0, y0, x1, y1 = grid.extent
    fig, ax = plt.subplots(figsize=(7, 7 * (y1 - y0) / max(x1 - x0, 1e-9) + 0.5), dpi=110)
    ax.imshow(grid.blocked, origin="lower", extent=(x0, x1, y0, y1), cmap="Greys", vmin=0, vmax=1.3)
    q = np.column_stack([trajectory[f"q{k}"] for k in range(1, 7)])
    footprints = PerConfiguration(robot.footprint)
    for k in range(0, len(q), every):
        for ring in footprints(q[k]).placed(
            trajectory["x"][k], trajectory["y"][k], trajectory["theta"][k]
        ):
            if len(ring) >= 3:
                ax.add_patch(
                    PolygonPatch(ring, closed=True, fc="tab:orange", ec="none", alpha=0.25)
                )
    earlier = (plans or [])[:-1]
    for k, plan in enumerate(earlier):
        points = np.asarray(plan["points"])
        ax.plot(
            points[:, 0],
            points[:, 1],
            "--",
            color="tab:blue",
            lw=0.8,
            alpha=0.3,
            label="earlier global paths" if k == 0 else None,
        )
    ax.plot(
        global_path[:, 0],
        global_path[:, 1],
        "--",
        color="tab:blue",
        lw=1.2,
        label="last global path" if earlier else "global path",
    )
    for k, plan in enumerate((plans or [])[1:]):
        x, y = plan["pose"][:2]
        ax.plot(x, y, "x", color="tab:blue", ms=7, mew=1.5, label="replanned" if k == 0 else None)
    ax.plot(trajectory["x"], trajectory["y"], color="tab:red", lw=1.5, label="trajectory")
    labelled = set()
    for r in reconfigurations or ():
        back = same_arm_pose(r["to"], q[0])
        label = "arm back to its pose" if back else "arm stowed"
        ax.plot(
            r["pose"][0],
            r["pose"][1],
            "^" if back else "v",
            color="tab:purple",
            ms=9,
            label=None if label in labelled else label,
        )
        labelled.add(label)
    ax.plot(trajectory["x"][0], trajectory["y"][0], "go", ms=6, label="start")
    ax.plot(*global_path[-1], "r*", ms=10, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title, fontsize=10)
    return _save(fig, path)


def plot_clearance(report: dict, path: Path, title: str = "") -> Path:
    """Clearance over time per robot part (a report from `clearance_report`)."""
    fig, ax = plt.subplots(figsize=(8, 4), dpi=110)
    t = np.asarray(report["t"])
    for name, values in report["parts"].items():
        label = name if name == "base" else name.removeprefix("ur5_").removesuffix("_link")
        label = "arm base" if label == "base" and name != "base" else label
        ax.plot(t, values, lw=2.0 if name == "base" else 1.2, label=label)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("exact clearance (m)")
    ax.set_ylim(min(-0.05, min(report["min_m"].values()) - 0.05), None)
    ax.legend(loc="upper right", fontsize=7, ncol=3)
    ax.set_title(title or f"closest: {report['closest_part']} at t = {report['closest_t']:.1f} s")
    return _save(fig, path)


def plot_planner_paths(grid, paths: dict, start, goal, path: Path, title: str = "") -> Path:
    """The paths `(N, 2)` of several planners (by name) on one map."""
    x0, y0, x1, y1 = grid.extent
    fig, ax = plt.subplots(figsize=(6, 6), dpi=110)
    ax.imshow(grid.blocked, origin="lower", extent=(x0, x1, y0, y1), cmap="Greys", vmin=0, vmax=1.3)
    for name, points in paths.items():
        points = np.asarray(points)
        if len(points):
            ax.plot(points[:, 0], points[:, 1], lw=1.4, label=name)
    ax.plot(*np.asarray(start)[:2], "go", ms=6)
    ax.plot(*np.asarray(goal)[:2], "r*", ms=10)
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(title, fontsize=9)
    return _save(fig, path)


def plot_safety_distribution(safety: dict, path: Path) -> Path:
    """Box plot of the safety distance (metres) each planner kept, one value per problem."""
    fig, ax = plt.subplots(figsize=(8, 4), dpi=110)
    names = [n for n, v in safety.items() if len(v)]
    ax.boxplot([safety[n] for n in names], tick_labels=names, showfliers=True)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("safety distance (m)")
    ax.tick_params(axis="x", labelrotation=30, labelsize=8)
    return _save(fig, path)
