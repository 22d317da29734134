"""Robots as still pictures: voxel grids in EvoGym's colours.

Still pictures
    :func:`body_image` draws a body (``n×n`` grid, rows top-to-bottom) as a PIL image, one square of
    ``cell`` pixels per voxel; :func:`draw_body` writes it to a PNG or draws it into a matplotlib
    ``Axes``.  Colours are EvoGym's renderer's (``simulator/SimulatorCPP/Interface.cpp`` and
    ``Colors.h`` of evogym 2.0.0): rigid and fixed 0.15 grey ``#262626``, soft 0.75 grey ``#bfbfbf``,
    actuators at rest orange ``#fd8e3e`` (horizontal) and blue ``#6dafd6`` (vertical), entry 49 of
    the renderer's 100-entry actuation colour ramps; empty cells are white.

Rollouts (moving pictures, controllers) are in :mod:`autorobotist.report.rollout`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image, ImageDraw

from autorobotist.design.body import Body

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

__all__ = [
    "VOXEL_COLORS",
    "actuator_color",
    "body_image",
    "draw_body",
]

RGB = tuple[int, int, int]


def hex_rgb(c: str) -> RGB:
    return int(c[1:3], 16), int(c[3:5], 16), int(c[5:7], 16)


RIGID = "#262626"
SOFT = "#bfbfbf"
H_ACT = "#fd8e3e"
V_ACT = "#6dafd6"
EMPTY = "#ffffff"
BACKGROUND = "#f4f5f7"
"""EvoGym's renderer background (244, 245, 247)."""
GRID_LINE = "#cccccc"
"""EvoGym's 0.8-grey background grid, one line per voxel."""
SURFACE_EDGE = "#003f5c"
"""EvoGym's object outline colour (0, 63, 92)."""
CELL_GAP = "#e3e3e3"
"""Lines between the cells of a still picture."""

VOXEL_COLORS: dict[int, str] = {0: EMPTY, 1: RIGID, 2: SOFT, 3: H_ACT, 4: V_ACT, 5: RIGID}
"""Voxel type → colour (5 = FIXED, environment geometry only)."""

# EvoGym's actuation ramps (Colors.h), every 5th entry and the last: index 0 fully extended (light),
# 50 at rest, 99 fully contracted (dark).  Interpolated linearly in between.
_RAMP_INDEX = (*range(0, 100, 5), 99)
ORANGE_RAMP = (
    (1.0, 0.96078, 0.92156), (0.99841, 0.93701, 0.87561), (0.99683, 0.91325, 0.82966),
    (0.99524, 0.88366, 0.77124), (0.99366, 0.8488, 0.70152), (0.99215, 0.81299, 0.63093),
    (0.99215, 0.75912, 0.54379), (0.99215, 0.70524, 0.45664), (0.99215, 0.65228, 0.37678),
    (0.99215, 0.6, 0.30231), (0.99025, 0.54723, 0.22879), (0.97124, 0.49019, 0.16383),
    (0.95222, 0.43315, 0.09887), (0.92133, 0.37908, 0.05668), (0.8833, 0.32679, 0.02816),
    (0.83885, 0.27807, 0.00439), (0.75805, 0.24955, 0.00756), (0.67724, 0.22103, 0.01073),
    (0.60926, 0.19572, 0.01283), (0.54747, 0.17195, 0.01441), (0.49803, 0.15294, 0.01568),
)
BLUE_RAMP = (
    (0.96862, 0.98431, 1.0), (0.92901, 0.95896, 0.98732), (0.8894, 0.93361, 0.97464),
    (0.85062, 0.90825, 0.96197), (0.81259, 0.8829, 0.94929), (0.7733, 0.85747, 0.93614),
    (0.70992, 0.83054, 0.91396), (0.64654, 0.8036, 0.89178), (0.57314, 0.76664, 0.87233),
    (0.49233, 0.72228, 0.8549), (0.41311, 0.67791, 0.83668), (0.34814, 0.63355, 0.81132),
    (0.28318, 0.58918, 0.78597), (0.22614, 0.53986, 0.75963), (0.17385, 0.48758, 0.73269),
    (0.12346, 0.43553, 0.70386), (0.08385, 0.38482, 0.66425), (0.04424, 0.33412, 0.62463),
    (0.03137, 0.28235, 0.55935), (0.03137, 0.23006, 0.48171), (0.03137, 0.18823, 0.4196),
)
RAMP_LEVELS = 24
"""Shades per actuator ramp in GIF frames (palette images)."""


def ramp_color(table: Sequence[tuple[float, float, float]], index: float) -> RGB:
    arr = np.asarray(table)
    rgb = [np.interp(index, _RAMP_INDEX, arr[:, k]) for k in range(3)]
    return tuple(round(255 * float(v)) for v in rgb)  # type: ignore[return-value]


def actuator_color(voxel: int, ratio: float) -> RGB:
    """Colour of an actuator (3 horizontal, 4 vertical) at ``ratio`` = current / rest length.

    As EvoGym's ``setColorInterval``: ratio > 1 (extended) maps to ramp index ``(2 - ratio)·50``
    (lighter), ratio < 1 (contracted) to ``50 + (1 - ratio)·50`` (darker), clipped to the ramp.
    """
    return ramp_color(BLUE_RAMP if voxel == 4 else ORANGE_RAMP, actuator_ramp_index(ratio))


def actuator_ramp_index(ratio: float) -> float:
    """EvoGym's ``setColorInterval`` ramp index (0–99) of an actuator at ``ratio`` = current / rest length."""
    if ratio > 1.0:
        return min(max((2.0 - ratio) * 50.0, 0.0), 50.0)
    if ratio < 1.0:
        return min(50.0 + (1.0 - ratio) * 50.0, 99.0)
    return 49.0


# ---------------------------------------------------------------------------------------------
# Still pictures
# ---------------------------------------------------------------------------------------------
def _grid_of(body: Body | Sequence[Sequence[int]] | np.ndarray) -> np.ndarray:
    if isinstance(body, Body):
        return np.asarray(body.grid, dtype=int)
    arr = np.asarray(body, dtype=int)
    if arr.ndim != 2:
        raise ValueError(f"a body must be a 2-D grid of voxel types, got shape {arr.shape}")
    return arr


def body_image(body: Body | Sequence[Sequence[int]] | np.ndarray, cell: int = 16, gap: int = 1) -> Image.Image:
    """The body as an RGB image of ``(cols·cell + gap) × (rows·cell + gap)`` pixels.

    One square per voxel in :data:`VOXEL_COLORS`, separated by ``gap``-pixel light lines (0: none).
    """
    grid = _grid_of(body)
    rows, cols = grid.shape
    if cell < 1:
        raise ValueError(f"cell must be >= 1 pixel, got {cell}")
    img = Image.new("RGB", (cols * cell + gap, rows * cell + gap), CELL_GAP if gap else EMPTY)
    d = ImageDraw.Draw(img)
    for r in range(rows):
        for c in range(cols):
            x0, y0 = c * cell + gap, r * cell + gap
            d.rectangle((x0, y0, x0 + cell - gap - 1, y0 + cell - gap - 1),
                        fill=VOXEL_COLORS.get(int(grid[r, c]), "#ff00ff"))
    return img


def draw_body(body: Body | Sequence[Sequence[int]] | np.ndarray, target: str | Path | Axes, cell: int = 16,
              gap: int = 1, title: str | None = None) -> Path | Axes:
    """Draw ``body`` into ``target``: a file path (PNG via Pillow) or a matplotlib ``Axes``.

    For a path, the picture is :func:`body_image` (``cell`` pixels per voxel) and the path is returned.
    For an ``Axes``, one unit square per voxel is drawn (``cell`` is ignored), the axes are made
    equal-aspect and bare, ``title`` is set, and the axes are returned.
    """
    if isinstance(target, (str, Path)):
        path = Path(target)
        path.parent.mkdir(parents=True, exist_ok=True)
        body_image(body, cell, gap).save(path)
        return path
    from matplotlib.patches import Rectangle

    grid = _grid_of(body)
    rows, cols = grid.shape
    ax = target
    for r in range(rows):
        for c in range(cols):
            ax.add_patch(Rectangle((c, rows - 1 - r), 1, 1, facecolor=VOXEL_COLORS.get(int(grid[r, c]), "#ff00ff"),
                                   edgecolor=CELL_GAP, linewidth=0.5))
    ax.set_xlim(0, cols)
    ax.set_ylim(0, rows)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for spine in ax.spines.values():
        spine.set_visible(False)
    if title:
        ax.set_title(title, fontsize="small")
    return ax
