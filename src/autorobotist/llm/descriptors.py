"""Scale-free structural descriptors of a body (what the offline heuristic reasons with).

:func:`body_descriptors` gives actuator share, horizontal-vs-vertical actuator balance, left-right
symmetry, ground support and feet count, height / width profile, fill ratio, rigid and soft shares
and centre of mass, each in [0, 1] (feet: a count); :func:`classify_structure` names the coarse
structure word they suggest.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from autorobotist.design.body import Body

# ----- descriptors ---------------------------------------------------------------------------------
#: Descriptor names; all in [0, 1] except ``feet`` (a count).
DESCRIPTORS: tuple[str, ...] = (
    "fill",
    "actuator_share",
    "h_share",
    "rigid_share",
    "soft_share",
    "symmetry",
    "support",
    "feet",
    "height",
    "width",
    "com_x",
    "com_y",
    "lower_actuation",
    "taper",
)
#: Distance scale of each descriptor (a difference of one scale unit counts 1).
SCALE: dict[str, float] = {d: 1.0 for d in DESCRIPTORS} | {"feet": 2.0}
#: Smallest change of a descriptor that ``diagnose`` treats as a clear structural change.
CLEAR_CHANGE: dict[str, float] = {
    "fill": 0.04,
    "actuator_share": 0.06,
    "h_share": 0.15,
    "rigid_share": 0.06,
    "soft_share": 0.06,
    "symmetry": 0.08,
    "support": 0.12,
    "feet": 1.0,
    "height": 0.1,
    "width": 0.1,
    "com_x": 0.06,
    "com_y": 0.06,
    "lower_actuation": 0.12,
    "taper": 0.15,
}


def body_descriptors(body: Body | np.ndarray | Sequence[Sequence[int]]) -> dict[str, float]:
    """Scale-free structural descriptors of a body (grid of shape ``(n, n)``).

    Shape measures use the bounding box of the non-empty voxels: ``support`` is the occupied share of
    its bottom row, ``feet`` the number of separate runs there, ``height`` / ``width`` its extent as a
    share of the grid, ``com_x`` / ``com_y`` the centroid within it (0 = left / top), ``symmetry``
    the share of occupied cells matching their left-right mirror (type included), ``lower_actuation``
    the share of actuators in its lower half and ``taper`` the height difference between its left
    and right halves.  Type shares are relative to the number of non-empty voxels.
    """
    g = body.grid if isinstance(body, Body) else np.asarray(body)
    occ = g > 0
    total = int(occ.sum())
    if total == 0:
        return {d: 0.0 for d in DESCRIPTORS} | {
            "h_share": 0.5,
            "com_x": 0.5,
            "com_y": 0.5,
            "lower_actuation": 0.5,
        }
    n_rows, n_cols = g.shape
    rows = np.flatnonzero(occ.any(axis=1))
    cols = np.flatnonzero(occ.any(axis=0))
    b = g[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    ob = b > 0
    h, w = b.shape
    is_h = b == 3
    act = is_h | (b == 4)
    n_act = int(act.sum())
    mirror = b[:, ::-1]
    union = ob | (mirror > 0)
    bottom = ob[-1].astype(np.int8)
    feet = int(np.count_nonzero(np.diff(np.concatenate(([0], bottom, [0]))) == 1))
    rr, cc = np.nonzero(ob)
    idx = np.arange(h) * 2 + 1
    lower_w = np.where(idx > h, 1.0, np.where(idx == h, 0.5, 0.0))
    top = np.where(ob.any(axis=0), ob.argmax(axis=0), h)
    col_h = (h - top) / h
    taper = abs(float(col_h[(w + 1) // 2 :].mean() - col_h[: w // 2].mean())) if w >= 2 else 0.0
    return {
        "fill": total / float(n_rows * n_cols),
        "actuator_share": n_act / total,
        "h_share": float(is_h.sum()) / n_act if n_act else 0.5,
        "rigid_share": float((b == 1).sum()) / total,
        "soft_share": float((b == 2).sum()) / total,
        "symmetry": float(((b == mirror) & union).sum()) / float(union.sum()),
        "support": float(bottom.mean()),
        "feet": float(feet),
        "height": h / float(n_rows),
        "width": w / float(n_cols),
        "com_x": float(cc.mean()) / (w - 1) if w > 1 else 0.5,
        "com_y": float(rr.mean()) / (h - 1) if h > 1 else 0.5,
        "lower_actuation": float((act.sum(axis=1) * lower_w).sum()) / n_act if n_act else 0.5,
        "taper": taper,
    }


def classify_structure(d: Mapping[str, float]) -> str:
    """One coarse structure word for descriptors ``d`` (a word of :data:`STRUCTURES`)."""
    if d["fill"] >= 0.85 and d["rigid_share"] >= 0.25:
        return "shell"
    if d["feet"] >= 3:
        return "tripod"
    if d["feet"] == 2:
        return "arch"
    if d["height"] <= 0.5 and d["width"] >= 0.8:
        return "beam"
    if d["width"] <= 0.5 and d["height"] >= 0.8:
        return "column"
    if d["taper"] >= 0.35:
        return "wedge"
    if d["symmetry"] < 0.55 and abs(d["com_x"] - 0.5) >= 0.12:
        return "tail"
    if d["rigid_share"] >= 0.3:
        return "frame"
    return "crawler"
