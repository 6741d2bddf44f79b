"""Matplotlib figures written to files (headless: the Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon as PolygonPatch

from npfield_wb.footprint.footprint import Footprint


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
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
