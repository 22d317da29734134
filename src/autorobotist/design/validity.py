"""Validity checks that name each violation, and a conservative local repair.

A feasible body is square of the expected size, holds only voxel types 0-4, has a single
4-connected component of non-empty voxels and at least one actuator (3 or 4).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from autorobotist.design.body import ACTUATORS, Body, Voxel

# Violation codes (stable strings: they are stored in run records and shown to users).
WRONG_SHAPE = "wrong_shape"
ILLEGAL_VALUE = "illegal_value"
FIXED_VOXEL = "fixed_voxel"
EMPTY_BODY = "empty_body"
DISCONNECTED = "disconnected"
NO_ACTUATOR = "no_actuator"


@dataclass(frozen=True)
class Violation:
    """One reason a body is not feasible: a stable ``code`` and a human-readable ``message``."""

    code: str
    message: str
    cells: tuple[tuple[int, int], ...] = ()

    def __str__(self) -> str:
        return f"{self.code}: {self.message}"


class InvalidBodyError(ValueError):
    """Raised where a feasible body is required; carries the violations."""

    def __init__(self, violations: list[Violation]):
        self.violations = list(violations)
        super().__init__("invalid body: " + "; ".join(str(v) for v in self.violations))


def components(grid: np.ndarray) -> list[list[tuple[int, int]]]:
    """4-connected components of non-empty cells, largest first; each a list of (row, col)."""
    n_rows, n_cols = grid.shape
    seen = np.zeros(grid.shape, dtype=bool)
    comps: list[list[tuple[int, int]]] = []
    for r0 in range(n_rows):
        for c0 in range(n_cols):
            if grid[r0, c0] == 0 or seen[r0, c0]:
                continue
            stack = [(r0, c0)]
            seen[r0, c0] = True
            comp: list[tuple[int, int]] = []
            while stack:
                r, c = stack.pop()
                comp.append((r, c))
                for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                    rr, cc = r + dr, c + dc
                    if 0 <= rr < n_rows and 0 <= cc < n_cols and grid[rr, cc] != 0 and not seen[rr, cc]:
                        seen[rr, cc] = True
                        stack.append((rr, cc))
            comps.append(sorted(comp))
    comps.sort(key=len, reverse=True)
    return comps


def check(body: Body, size: int | None = None) -> list[Violation]:
    """All violations of ``body`` (empty list when feasible). ``size`` is the required side n."""
    g = body.grid
    out: list[Violation] = []
    n_rows, n_cols = g.shape
    if n_rows != n_cols or (size is not None and n_rows != size):
        want = f"{size}x{size}" if size is not None else "square"
        out.append(Violation(WRONG_SHAPE, f"expected a {want} grid, got {n_rows}x{n_cols}"))
    fixed = np.argwhere(g == Voxel.FIXED)
    if len(fixed):
        out.append(
            Violation(
                FIXED_VOXEL,
                f"{len(fixed)} voxel(s) of type 5 (FIXED), which exists only in environment geometry",
                tuple((int(r), int(c)) for r, c in fixed),
            )
        )
    bad = np.argwhere((g < 0) | (g > Voxel.FIXED))
    if len(bad):
        vals = sorted({int(g[r, c]) for r, c in bad})
        out.append(
            Violation(
                ILLEGAL_VALUE,
                f"{len(bad)} voxel(s) outside 0-4: values {vals}",
                tuple((int(r), int(c)) for r, c in bad),
            )
        )
    legal = np.where((g >= 0) & (g <= 4), g, 0)
    comps = components(legal)
    if not comps:
        out.append(Violation(EMPTY_BODY, "the body has no voxels"))
    elif len(comps) > 1:
        stray = tuple(cell for comp in comps[1:] for cell in comp)
        out.append(
            Violation(
                DISCONNECTED,
                f"{len(comps)} separate groups under 4-connectivity (sizes {[len(c) for c in comps]})",
                stray,
            )
        )
    if comps and not np.isin(legal, ACTUATORS).any():
        out.append(Violation(NO_ACTUATOR, "no actuator: at least one voxel must be 3 (H_ACT) or 4 (V_ACT)"))
    return out


def is_valid(body: Body, size: int | None = None) -> bool:
    return not check(body, size)


def require_valid(body: Body, size: int | None = None) -> Body:
    """Return ``body`` or raise :class:`InvalidBodyError` naming every violation."""
    v = check(body, size)
    if v:
        raise InvalidBodyError(v)
    return body


@dataclass
class RepairResult:
    """Outcome of :func:`repair`: the repaired body (or None) and what was done or why not."""

    body: Body | None
    actions: list[str] = field(default_factory=list)
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.body is not None


MAX_REPAIR_CELLS = 2
"""A repair changes at most this many cells in all; a body needing more is refused, so a repaired body is
still the design that was proposed (its evidence is credited to that design)."""


def repair(body: Body, size: int | None = None, max_stray: int = 1,
           max_cells: int = MAX_REPAIR_CELLS) -> RepairResult:
    """Fix only local, unambiguous problems; otherwise say why not.

    Repairs: FIXED (5) and out-of-range values become empty when that cell is isolated, else soft;
    detached groups of at most ``max_stray`` voxels are removed when one main component is clearly
    the largest; a body with no actuator gets one when exactly one cell of the main body is an
    obvious candidate (the single soft voxel, or the single rigid voxel when no soft exists).
    **Local** means at most ``max_cells`` (:data:`MAX_REPAIR_CELLS`, 2) cells change in all: a body with
    more FIXED / out-of-range cells, or needing more changes together, is refused with the count (it
    would be evaluated, and credited to a rule, as a body the model did not write).  Wrong shapes are
    never repaired.
    """
    g = np.array(body.grid, dtype=np.int64)
    actions: list[str] = []
    n_rows, n_cols = g.shape
    if n_rows != n_cols or (size is not None and n_rows != size):
        want = f"{size}x{size}" if size is not None else "square"
        return RepairResult(None, actions, f"wrong shape {n_rows}x{n_cols} (expected {want}) cannot be repaired")
    bad = np.argwhere((g < 0) | (g > 4))
    if len(bad) > max_cells:
        return RepairResult(None, actions, f"{len(bad)} cells hold FIXED (5) or out-of-range values; a repair "
                                           f"changes at most {max_cells} cells (not a local fix)")
    for r, c in bad:
        neighbours = [
            g[rr, cc]
            for rr, cc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1))
            if 0 <= rr < n_rows and 0 <= cc < n_cols and 0 < g[rr, cc] <= 4
        ]
        new = Voxel.SOFT if neighbours else Voxel.EMPTY
        actions.append(f"illegal value {int(g[r, c])} -> {Voxel(new).name.lower()}")
        g[r, c] = new
    comps = components(g)
    if not comps:
        return RepairResult(None, actions, "empty body: nothing to repair")
    if len(comps) > 1:
        stray = comps[1:]
        n_stray = sum(len(c) for c in stray)
        if len(comps[0]) <= n_stray or any(len(c) > max_stray for c in stray):
            return RepairResult(
                None,
                actions,
                f"disconnected into groups of sizes {[len(c) for c in comps]}: no unambiguous local fix",
            )
        if len(actions) + n_stray > max_cells:
            return RepairResult(None, actions, f"{len(actions)} illegal cell(s) and {n_stray} stray voxel(s): a "
                                               f"repair changes at most {max_cells} cells (not a local fix)")
        for comp in stray:
            for r, c in comp:
                actions.append(f"removed stray {Voxel(int(g[r, c])).name.lower()} voxel")
                g[r, c] = 0
    if not np.isin(g, ACTUATORS).any():
        soft = np.argwhere(g == Voxel.SOFT)
        rigid = np.argwhere(g == Voxel.RIGID)
        cand = soft if len(soft) else rigid
        if len(cand) != 1:
            return RepairResult(
                None, actions, f"no actuator and {len(cand)} candidate cells: which to flip is ambiguous"
            )
        if len(actions) + 1 > max_cells:
            return RepairResult(None, actions, f"no actuator after {len(actions)} other repairs: a repair changes "
                                               f"at most {max_cells} cells (not a local fix)")
        r, c = cand[0]
        actions.append(f"flipped the single {Voxel(int(g[r, c])).name.lower()} voxel to a vertical actuator")
        g[r, c] = Voxel.V_ACT
    fixed = Body(g)
    remaining = check(fixed, size)
    if remaining:
        return RepairResult(None, actions, "still invalid after repair: " + "; ".join(map(str, remaining)))
    return RepairResult(fixed, actions, "")
