"""Cross-section picture of a groove with its planned beads and torch directions (PNG).

matplotlib with the Agg backend (no display). Coordinates: x, z of the seam
frame {S} in mm.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from weld_scheduler.planner import Schedule  # noqa: E402


def _band_edges(schedule: Schedule, z_mm: np.ndarray, layer_left: float,
                layer_right: float, is_cap: bool) -> tuple[np.ndarray, np.ndarray]:
    groove = schedule.groove
    top = groove.lower_top_mm()
    left = np.asarray(groove.wall_x_mm(np.minimum(z_mm, top), -1), dtype=float)
    right = np.asarray(groove.wall_x_mm(np.minimum(z_mm, top), +1), dtype=float)
    if is_cap:
        above = z_mm > top
        left = np.where(above, layer_left, left)
        right = np.where(above, layer_right, right)
    return left, right


def draw_cross_section(schedule: Schedule, path: str | Path, title: str = '') -> Path:
    """Draw the groove, the planned beads per layer and the torch directions to a PNG.

    Beads are drawn as the slices of each layer between the midpoints of
    neighbouring bead centres (their area is what the planner deposits);
    arrows show each pass's wire direction at its aim point.

    Args:
        schedule: The schedule to draw.
        path: PNG file to write (folder must exist).
        title: Figure title.

    Returns:
        The path written.
    """
    fig, ax = plt.subplots(figsize=(8, 5), dpi=120)
    plot_cross_section(ax, schedule, title)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f'.{path.name}.tmp')
    try:
        fig.savefig(tmp, format='png')
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if tmp.exists():
            tmp.unlink()
    return path


def plot_cross_section(ax, schedule: Schedule, title: str = '') -> None:
    """Draw the groove, the planned beads per layer and the torch directions on an Axes.

    Coordinates are the seam frame's x and z, mm (see :func:`draw_cross_section`).

    Args:
        ax: A matplotlib Axes.
        schedule: The schedule to draw.
        title: Axes title (default: procedure, passes, layers, cost).
    """
    groove = schedule.groove
    t, face, gap = groove.thickness_mm, groove.root_face_mm, groove.root_gap_mm
    top_half = float(groove.wall_x_mm(t, +1))
    plate = top_half + 6.0
    for side in (-1, 1):
        outline = [(side * plate, 0.0), (side * gap / 2, 0.0), (side * gap / 2, face),
                   (float(groove.wall_x_mm(t, side)), t), (side * plate, t)]
        ax.add_patch(Polygon(outline, closed=True, facecolor='#c8c8c8', edgecolor='black', lw=1))
    ax.add_patch(Polygon([(-plate, 0), (plate, 0), (plate, -1.5), (-plate, -1.5)], closed=True,
                         facecolor='#e8e0d0', edgecolor='#888888', lw=0.8, hatch='//'))
    colours = plt.cm.viridis(np.linspace(0.1, 0.9, max(len(schedule.layers), 1)))
    passes_by_layer: dict[int, list] = {}
    for p in schedule.passes:
        passes_by_layer.setdefault(p.layer, []).append(p)
    for layer, colour in zip(schedule.layers, colours):
        z = np.linspace(layer.base_z_mm, layer.top_z_mm, 24)
        left, right = _band_edges(schedule, z, layer.left_wall_mm, layer.right_wall_mm,
                                  layer.kind == 'cap')
        centres = [p.offset_mm for p in passes_by_layer.get(layer.number, [])]
        cuts = [-np.inf] + [0.5 * (a + b) for a, b in zip(centres[:-1], centres[1:])] + [np.inf]
        for k, p in enumerate(passes_by_layer.get(layer.number, [])):
            lo = np.maximum(left, cuts[k])
            hi = np.minimum(right, cuts[k + 1])
            keep = hi > lo
            if not np.any(keep):
                continue
            outline = np.vstack([np.column_stack([lo[keep], z[keep]]),
                                 np.column_stack([hi[keep], z[keep]])[::-1]])
            ax.add_patch(Polygon(outline, closed=True, facecolor=colour, edgecolor='white',
                                 lw=0.8, alpha=0.9))
            ax.text(p.offset_mm, 0.5 * (layer.base_z_mm + layer.top_z_mm), str(p.index),
                    ha='center', va='center', fontsize=7, color='black')
    for p in schedule.passes:
        origin = p.start_pose.position_mm
        wire = p.start_pose.rotation[:, 0]          # tool X: along the wire
        length = 3.0
        ax.annotate('', xy=(origin[0], origin[2]),
                    xytext=(origin[0] - length * wire[0] / max(np.hypot(wire[0], wire[2]), 1e-9),
                            origin[2] - length * wire[2] / max(np.hypot(wire[0], wire[2]), 1e-9)),
                    arrowprops={'arrowstyle': '->', 'color': 'red', 'lw': 1.0})
    ax.axhline(t, color='black', lw=0.4, ls=':')
    ax.set_xlim(-plate, plate)
    ax.set_ylim(-2.0, t + 5.0)
    ax.set_aspect('equal')
    ax.set_xlabel('x across the seam, mm (seam frame {S})')
    ax.set_ylabel('z above the back surface, mm')
    c = schedule.cost
    ax.set_title(title or f'{schedule.procedure_name}: {len(schedule.passes)} passes, '
                 f'{len(schedule.layers)} layers, C={c.total:.3f}', fontsize=10)
