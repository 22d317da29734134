"""Robots moving: headless rollouts as GIFs, and the controllers that drive them.

Moving pictures (no X display, no OpenGL)
    :func:`simulate` steps ``make_env(task, size, body)`` with an ``(steps, n_act)`` action array and
    records every object's point positions (``sim.object_pos_at_time``, shape ``(2, n_points)`` in
    voxel units) after each step.  :func:`object_mesh` rebuilds which simulator points are the four
    corners of each voxel by replaying the simulator's own point-creation order
    (``ObjectCreator::read_object_from_array``: voxels scanned row by row from the top, corners
    TL, TR, BL, BR, shared with already created connected neighbours) and checks it against the
    positions at time 0 (falling back to matching corners by position).  :func:`render_frames`
    draws each frame as voxel polygons (actuators shaded by their current length, as EvoGym does),
    object outlines, the 1-voxel background grid and a caption, with a camera that follows the
    robot; :func:`write_gif` writes the frames with Pillow.

Controllers for rollouts (:func:`controller_for`)
    - ``open-loop`` runs: the protocol's best periodic gait, read from the evaluation's stored details
      (``details["best"]``, ``details["action"]``) or, when absent, recomputed by re-running the
      protocol (deterministic); replaying it for the protocol's episode length reproduces the fitness.
    - ``paper`` / ``ppo-short`` runs that kept their policies (``run --keep-policies``): the trained
      PPO controller that earned the fitness (:class:`~autorobotist.evaluation.protocols.ppo.
      PolicyController`: mean action, frozen observation statistics, the +1 action offset), closed loop;
      its return reproduces the best evaluation episode.
    - otherwise (``debug``, or a PPO body whose policy was not kept): a quick open-loop gait search
      (:data:`QUICK_GAIT_PARAMS`), labelled as such: it is *not* the trained policy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from autorobotist.design.body import Body
from autorobotist.report.data import ReportError, RunData, load_run
from autorobotist.report.draw import (
    BACKGROUND,
    BLUE_RAMP,
    GRID_LINE,
    ORANGE_RAMP,
    RAMP_LEVELS,
    RGB,
    SURFACE_EDGE,
    VOXEL_COLORS,
    actuator_ramp_index,
    hex_rgb,
    ramp_color,
)

if TYPE_CHECKING:  # pragma: no cover
    from autorobotist.store.run import EvalRecord

__all__ = [
    "QUICK_GAIT_PARAMS",
    "Gait",
    "RolloutController",
    "RolloutResult",
    "Trajectory",
    "VoxelMesh",
    "controller_for",
    "object_mesh",
    "render_frames",
    "rollout_gif",
    "rollout_run",
    "simulate",
    "write_gif",
]


# ---------------------------------------------------------------------------------------------
# Simulator meshes: which points are the corners of which voxel
# ---------------------------------------------------------------------------------------------
@dataclass
class VoxelMesh:
    """The voxels of one simulated object and their corner points.

    ``types`` has shape ``(m,)`` (voxel types of the non-empty cells, scan order from the top row),
    ``cells`` ``(m, 2)`` their (row, col) in the object's grid (row 0 at the top), ``corners``
    ``(m, 4)`` point indices (top-left, top-right, bottom-right, bottom-left: a polygon), ``surface``
    ``(k, 2)`` point-index pairs of the outline edges.  ``matched`` says how the corners were found:
    ``"creation-order"`` (replayed and verified) or ``"position"`` (fallback).
    """

    name: str
    types: np.ndarray
    cells: np.ndarray
    corners: np.ndarray
    surface: np.ndarray
    n_points: int
    matched: str = "creation-order"


def _surface(corners: np.ndarray) -> np.ndarray:
    counts: dict[tuple[int, int], int] = {}
    for quad in corners:
        for k in range(4):
            a, b = int(quad[k]), int(quad[(k + 1) % 4])
            key = (a, b) if a < b else (b, a)
            counts[key] = counts.get(key, 0) + 1
    edges = [e for e, n in counts.items() if n == 1]
    return np.array(edges, dtype=int).reshape(-1, 2)


def _replay_creation(grid: np.ndarray, links: set[tuple[int, int]]) -> tuple[list[tuple[int, int]], np.ndarray, int]:
    """Replay EvoGym's point creation for a top-to-bottom ``grid`` with connected cell pairs ``links``.

    Returns the non-empty cells in scan order, their corner indices ``(m, 4)`` as (TL, TR, BL, BR)
    and the number of points created.
    """
    h, w = grid.shape

    def linked(a: tuple[int, int], b: tuple[int, int]) -> bool:
        return (a, b) in links or (b, a) in links

    made: dict[tuple[int, int], list[int | None]] = {}
    cells: list[tuple[int, int]] = []
    n = 0
    # NULL in the C++ code is 0, so point 0 never counts as "already made"; it is only ever the first
    # voxel's top-left corner, which no later voxel shares.
    for y in range(h):
        for x in range(w):
            if grid[y, x] == 0:
                continue
            top = (y - 1, x) if linked((y, x), (y - 1, x)) else None
            left = (y, x - 1) if linked((y, x), (y, x - 1)) else None
            right = (y, x + 1) if linked((y, x), (y, x + 1)) else None
            top_left = (y - 1, x - 1) if ((top and linked(top, (y - 1, x - 1)))
                                          or (left and linked(left, (y - 1, x - 1)))) else None
            top_right = (y - 1, x + 1) if ((top and linked(top, (y - 1, x + 1)))
                                           or (right and linked(right, (y - 1, x + 1)))) else None

            def get(cell: tuple[int, int] | None, k: int) -> int | None:
                if cell is None or cell not in made:
                    return None
                v = made[cell][k]
                return v if v else None

            corner: list[int | None] = [None, None, None, None]  # TL, TR, BL, BR
            for cand in (get(top, 2), get(left, 1), get(top_left, 3)):
                if cand is not None:
                    corner[0] = cand
            for cand in (get(top, 3), get(top_right, 2)):
                if cand is not None:
                    corner[1] = cand
            left_br = get(left, 3)
            if left_br is not None:
                corner[2] = left_br
            for k in range(4):
                if corner[k] is None:
                    corner[k] = n
                    n += 1
            made[(y, x)] = corner
            cells.append((y, x))
    quads = np.array([made[c] for c in cells], dtype=int).reshape(-1, 4)
    return cells, quads, n


def object_mesh(obj: Any, pos0: np.ndarray) -> VoxelMesh:
    """The :class:`VoxelMesh` of an EvoGym ``WorldObject`` whose points are at ``pos0`` (2, n) at time 0.

    ``obj.grid`` is stored bottom row first and ``obj.neighbors`` maps ``Pair(x, y)`` (y from the
    bottom) to connected cells, as in ``evogym.world``.
    """
    grid = np.flipud(np.asarray(obj.grid, dtype=int))  # top row first, as the simulator sees it
    h = grid.shape[0]
    links: set[tuple[int, int]] = set()
    for key, neis in obj.neighbors.items():
        for nb in neis:
            links.add(((h - 1 - int(key.y), int(key.x)), (h - 1 - int(nb.y), int(nb.x))))
    cells, quads, n = _replay_creation(grid, links)
    pos0 = np.asarray(pos0, dtype=float)
    x0, y_top = float(obj.pos.x), float(obj.pos.y) + h
    expected = np.zeros((2, n))
    for (y, x), q in zip(cells, quads, strict=True):
        for k, (dx, dy) in enumerate(((0, 0), (1, 0), (0, 1), (1, 1))):
            expected[:, q[k]] = (x0 + x + dx, y_top - y - dy)
    matched = "creation-order"
    if pos0.shape != expected.shape or not np.allclose(pos0, expected, atol=1e-3):
        quads = _match_by_position(cells, x0, y_top, pos0)
        matched = "position"
    polygons = quads[:, [0, 1, 3, 2]]  # TL, TR, BR, BL
    types = np.array([grid[y, x] for y, x in cells], dtype=int)
    return VoxelMesh(str(obj.name), types, np.array(cells, dtype=int).reshape(-1, 2), polygons,
                     _surface(polygons), int(pos0.shape[1]), matched)


def _match_by_position(cells: list[tuple[int, int]], x0: float, y_top: float, pos0: np.ndarray) -> np.ndarray:
    """Fallback: each corner takes the lowest-index point at its time-0 position (shape ``(m, 4)``)."""
    lookup: dict[tuple[int, int], int] = {}
    for i in range(pos0.shape[1] - 1, -1, -1):
        lookup[(round(pos0[0, i] * 1000), round(pos0[1, i] * 1000))] = i
    quads = np.zeros((len(cells), 4), dtype=int)
    for j, (y, x) in enumerate(cells):
        for k, (dx, dy) in enumerate(((0, 0), (1, 0), (0, 1), (1, 1))):
            key = (round((x0 + x + dx) * 1000), round((y_top - y - dy) * 1000))
            if key not in lookup:
                raise RuntimeError(f"no simulator point at the corner of voxel ({y}, {x}) of the object")
            quads[j, k] = lookup[key]
    return quads


# ---------------------------------------------------------------------------------------------
# Simulation
# ---------------------------------------------------------------------------------------------
@dataclass
class Trajectory:
    """Positions of every object over an episode.

    ``positions[name]`` has shape ``(T + 1, 2, n_points)`` in voxel units (x right, y up): the state
    after reset and after each of the ``T`` steps taken.  ``episode_return`` sums the rewards.
    """

    task: str
    size: int
    body: Body
    meshes: dict[str, VoxelMesh]
    positions: dict[str, np.ndarray]
    episode_return: float
    steps: int
    terminated: bool
    robot: str = "robot"


def simulate(task: str, size: int, body: Body, actions: np.ndarray | Callable[[np.ndarray], np.ndarray],
             seed: int = 0, progress: bool = False, steps: int | None = None) -> Trajectory:
    """Run ``actions`` (shape ``(steps, n_act)``), or a closed-loop controller ``actions(obs) -> action``
    for ``steps`` steps, in ``make_env(task, size, body)`` and record positions.

    The episode is reset with ``seed`` (as the protocols do) and stops early when the env terminates
    or truncates.
    """
    from tqdm import tqdm

    from autorobotist.tasks.envs import make_env

    env = make_env(task, size, body)
    try:
        obs0, _ = env.reset(seed=seed)
        u = env.unwrapped
        sim = u.sim
        names = list(u.world.objects)
        t0 = sim.get_time()
        pos0 = {n: np.array(sim.object_pos_at_time(t0, n), dtype=float) for n in names}
        meshes = {n: object_mesh(u.world.objects[n], pos0[n]) for n in names}
        frames: dict[str, list[np.ndarray]] = {n: [pos0[n]] for n in names}
        total, terminated, k = 0.0, False, 0
        closed_loop = callable(actions)
        if closed_loop and steps is None:
            raise ValueError("simulate: a closed-loop controller needs steps")
        steps = int(steps) if closed_loop else int(actions.shape[0])  # type: ignore[union-attr]
        obs = obs0
        for k in tqdm(range(steps), desc="simulate", unit="step", disable=not progress, leave=False):
            action = actions(np.asarray(obs)) if closed_loop else actions[k]  # type: ignore[operator,index]
            obs, reward, term, trunc, _ = env.step(np.asarray(action, dtype=float))
            total += float(reward)
            t = sim.get_time()
            for n in names:
                frames[n].append(np.array(sim.object_pos_at_time(t, n), dtype=float))
            if term or trunc:
                terminated = True
                break
        taken = k + 1 if steps else 0
    finally:
        env.close()
    return Trajectory(task, size, body, meshes, {n: np.stack(v) for n, v in frames.items()}, total, taken,
                      terminated)


# ---------------------------------------------------------------------------------------------
# Frames
# ---------------------------------------------------------------------------------------------
class _Palette:
    """A fixed palette for GIF frames: named colours plus the two actuator ramps."""

    def __init__(self) -> None:
        self.colors: list[RGB] = []
        self.index: dict[str, int] = {}
        for name, c in (("background", BACKGROUND), ("grid", GRID_LINE), ("edge", SURFACE_EDGE),
                        ("text", "#1a1a1a"), ("white", "#ffffff"), ("panel", "#ffffff")):
            self.add(name, hex_rgb(c))
        for v, c in VOXEL_COLORS.items():
            self.add(f"voxel{v}", hex_rgb(c))
        self.ramp: dict[int, list[int]] = {3: [], 4: []}
        for v in (3, 4):
            for i in range(RAMP_LEVELS):
                idx = i * 99.0 / (RAMP_LEVELS - 1)
                self.ramp[v].append(self.add(f"ramp{v}-{i}", ramp_color(BLUE_RAMP if v == 4 else ORANGE_RAMP, idx)))

    def add(self, name: str, rgb: RGB) -> int:
        self.colors.append(rgb)
        self.index[name] = len(self.colors) - 1
        return self.index[name]

    def flat(self) -> list[int]:
        out = [v for rgb in self.colors for v in rgb]
        return out + [0] * (768 - len(out))

    def actuator(self, voxel: int, ratio: float) -> int:
        return self.ramp[voxel][round(actuator_ramp_index(ratio) * (RAMP_LEVELS - 1) / 99.0)]


def _actuator_ratio(voxel: int, quad: np.ndarray) -> float:
    """Current / rest length of an actuator polygon ``(4, 2)`` (TL, TR, BR, BL), rest length 1 voxel."""
    if voxel == 3:  # horizontal: top and bottom edges
        lengths = (np.linalg.norm(quad[1] - quad[0]), np.linalg.norm(quad[2] - quad[3]))
    else:  # vertical: left and right edges
        lengths = (np.linalg.norm(quad[3] - quad[0]), np.linalg.norm(quad[2] - quad[1]))
    return float(sum(lengths) / 2.0)


def render_frames(traj: Trajectory, width: int = 480, height: int = 270, scale: float = 18.0, stride: int = 1,
                  caption: str = "", progress: bool = False) -> list[Image.Image]:
    """Draw every ``stride``-th state of ``traj`` as a ``width × height`` palette image.

    ``scale`` is pixels per voxel.  The camera follows the robot's centre horizontally; vertically it
    stays put when the robot's whole vertical range fits in view, else it follows too.  ``caption`` is
    written at the top left with the step counter and the robot's horizontal displacement so far.
    """
    from tqdm import tqdm

    pal = _Palette()
    robot = traj.positions[traj.robot]  # (T+1, 2, n)
    view_w, view_h = width / scale, height / scale
    centre_x = robot[:, 0, :].mean(axis=1)
    y_lo, y_hi = float(robot[:, 1, :].min()), float(robot[:, 1, :].max())
    fixed_bottom = y_lo - 1.5 if (y_hi - y_lo) + 3.0 <= view_h else None
    font = ImageFont.load_default()
    frames: list[Image.Image] = []
    order = [n for n in traj.meshes if n != traj.robot] + [traj.robot]
    idx = list(range(0, robot.shape[0], max(1, int(stride))))
    if idx[-1] != robot.shape[0] - 1:
        idx.append(robot.shape[0] - 1)
    for t in tqdm(idx, desc="draw", unit="frame", disable=not progress, leave=False):
        left = float(centre_x[t]) - view_w / 2.0
        bottom = fixed_bottom if fixed_bottom is not None else float(robot[t, 1, :].mean()) - view_h / 2.0

        def to_px(xy: np.ndarray, left: float = left, bottom: float = bottom) -> np.ndarray:
            """(..., 2) voxel coordinates → pixel coordinates."""
            px = np.empty_like(xy)
            px[..., 0] = (xy[..., 0] - left) * scale
            px[..., 1] = height - (xy[..., 1] - bottom) * scale
            return px

        img = Image.new("P", (width, height), pal.index["background"])
        img.putpalette(pal.flat())
        d = ImageDraw.Draw(img)
        for gx in range(math.floor(left), math.ceil(left + view_w) + 1):
            x = (gx - left) * scale
            d.line((x, 0, x, height), fill=pal.index["grid"])
        for gy in range(math.floor(bottom), math.ceil(bottom + view_h) + 1):
            y = height - (gy - bottom) * scale
            d.line((0, y, width, y), fill=pal.index["grid"])
        for name in order:
            mesh = traj.meshes[name]
            pts = traj.positions[name][t].T  # (n, 2)
            polys = pts[mesh.corners]  # (m, 4, 2)
            lo, hi = polys[..., 0].min(axis=1), polys[..., 0].max(axis=1)
            visible = (hi >= left - 1) & (lo <= left + view_w + 1)
            px = to_px(polys)
            for j in np.flatnonzero(visible):
                v = int(mesh.types[j])
                color = pal.actuator(v, _actuator_ratio(v, polys[j])) if v in (3, 4) else pal.index[f"voxel{v}"]
                d.polygon([tuple(p) for p in px[j]], fill=color)
            if len(mesh.surface):
                seg = to_px(pts[mesh.surface])  # (k, 2, 2)
                for a, b in seg:
                    d.line((a[0], a[1], b[0], b[1]), fill=pal.index["edge"], width=1)
        moved = f"step {t}/{traj.steps}  moved {centre_x[t] - centre_x[0]:+.1f} voxels"
        text = f"{caption}  {moved}" if caption else moved
        box = d.textbbox((6, 4), text, font=font)
        d.rectangle((box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2), fill=pal.index["panel"])
        d.text((6, 4), text, fill=pal.index["text"], font=font)
        frames.append(img)
    return frames


def write_gif(frames: Sequence[Image.Image], path: str | Path, fps: float = 25.0) -> Path:
    """Write ``frames`` as a looping GIF at ``fps`` frames per second (GIF timing is in 10 ms units)."""
    if not frames:
        raise ValueError("no frames to write")
    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    duration = max(20, round(100.0 / fps) * 10)
    frames[0].save(path, format="GIF", save_all=True, append_images=list(frames[1:]), duration=duration, loop=0,
                   optimize=False, disposal=1)
    return path


# ---------------------------------------------------------------------------------------------
# Controllers and rollouts
# ---------------------------------------------------------------------------------------------
QUICK_GAIT_PARAMS: dict[str, Any] = {"frequencies": [4.0], "n_random": 0, "cem_iterations": 0, "n_final": 1}
"""Open-loop search for runs whose protocol stores no controller: the structured gaits at one frequency,
screened for 75 steps, the best one run for a full episode (about 1,300 env steps)."""


@dataclass(frozen=True)
class Gait:
    """A periodic open-loop actuation: ``a_i(t) = clip(centre + amplitude·sin(2π·f·t/T + φ_i), low, high)``.

    ``phases`` has shape ``(n_act,)`` in the env's action order; ``frequency`` is in cycles per
    ``time_unit_steps`` = T env steps (the ``open-loop`` protocol's parametrisation).
    """

    frequency: float
    phases: tuple[float, ...]
    centre: float = 1.1
    amplitude: float = 0.5
    time_unit_steps: int = 100
    name: str = ""

    def actions(self, steps: int, low: np.ndarray | float = 0.6, high: np.ndarray | float = 1.6) -> np.ndarray:
        """The action sequence, shape ``(steps, n_act)``."""
        t = np.arange(steps, dtype=float)[:, None]
        phases = np.asarray(self.phases, dtype=float)[None, :]
        wave = self.centre + self.amplitude * np.sin(2.0 * math.pi * self.frequency * t / self.time_unit_steps + phases)
        return np.clip(wave, low, high)

    @classmethod
    def from_details(cls, details: dict[str, Any]) -> Gait:
        """From an ``open-loop`` evaluation's details (``best`` and ``action``); KeyError if absent."""
        best, action = details["best"], details["action"]
        return cls(float(best["frequency"]), tuple(float(p) for p in best["phases"]), float(action["centre"]),
                   float(action["amplitude"]), int(action["time_unit_steps"]), str(best.get("label", "")))


@dataclass(frozen=True)
class RolloutController:
    """The actuation a rollout uses and how it relates to the run's fitness.

    ``exact`` is True when it is the controller that produced the recorded fitness; ``label`` says
    what it is in words (shown on the GIF and in reports); ``episode_steps`` is the episode length the
    fitness was measured over (None: unknown).
    """

    gait: Gait | None
    label: str
    exact: bool
    episode_steps: int | None = None
    policy: Callable[[np.ndarray], np.ndarray] | None = None
    """A closed-loop controller (observation → actuation) instead of ``gait``."""


def controller_for(body: Body, task: str, size: int, protocol: str, params: dict[str, Any], seed: int,
                   details: dict[str, Any] | None = None, policy: bytes | None = None) -> RolloutController:
    """The rollout controller for a body evaluated under ``protocol`` (see the module docstring);
    ``policy`` is a kept PPO policy file's bytes."""
    from autorobotist.evaluation.protocols import make_protocol

    if policy is not None:
        from autorobotist.evaluation.protocols.ppo import PolicyController

        ctrl = PolicyController(policy)
        if ctrl.meta.get("body_hash") not in (None, body.hash):
            raise ValueError(f"the policy file belongs to body {ctrl.meta.get('body_hash')}, not {body.hash}")
        label = (f"trained {protocol} policy (best evaluation, update {ctrl.meta.get('update')}): "
                 "the controller that earned the fitness")
        return RolloutController(None, label, True, None, ctrl)
    if protocol == "open-loop":
        details = details or {}
        if "best" not in details or "action" not in details:
            details = make_protocol(protocol, params).evaluate(body, task, size, seed).details
        gait = Gait.from_details(details)
        label = (f"open-loop gait '{gait.name}' at {gait.frequency:.2f}/{gait.time_unit_steps} steps "
                 "(the protocol's best)")
        return RolloutController(gait, label, True, details.get("episode_steps"))
    found = make_protocol("open-loop", QUICK_GAIT_PARAMS).evaluate(body, task, size, seed).details
    gait = Gait.from_details(found)
    what = "debug run: no controller exists" if protocol == "debug" else f"not the trained {protocol} policy"
    return RolloutController(gait, f"open-loop gait '{gait.name}' ({what})", False, None)


@dataclass
class RolloutResult:
    """What :func:`rollout_gif` wrote and measured."""

    path: Path
    controller: RolloutController
    episode_return: float
    steps: int
    frames: int
    mesh_match: str
    notes: list[str] = field(default_factory=list)


def rollout_gif(body: Body, task: str, size: int, path: str | Path, *, protocol: str = "debug",
                params: dict[str, Any] | None = None, seed: int = 0, details: dict[str, Any] | None = None,
                steps: int | None = None, fps: float = 25.0, max_frames: int = 160, caption: str = "",
                progress: bool = True, policy: bytes | None = None) -> RolloutResult:
    """Simulate ``body`` with :func:`controller_for`'s gait and write the rollout as a GIF at ``path``.

    ``steps`` defaults to the fitness episode length (else the task's episode length); at most
    ``max_frames`` frames are drawn (every k-th step).
    """
    from autorobotist.tasks import get_task
    from autorobotist.tasks.envs import make_env

    ctrl = controller_for(body, task, size, protocol, dict(params or {}), seed, details, policy)
    env = make_env(task, size, body)
    try:
        low = np.asarray(env.action_space.low, dtype=float)
        high = np.asarray(env.action_space.high, dtype=float)
        default_steps = int(env.spec.max_episode_steps or get_task(task).episode_steps)
    finally:
        env.close()
    n_steps = int(steps or ctrl.episode_steps or default_steps)
    if n_steps < 1:
        raise ValueError(f"steps must be >= 1, got {n_steps}")
    if ctrl.policy is not None:
        traj = simulate(task, size, body, ctrl.policy, seed=seed, progress=progress, steps=n_steps)
    else:
        assert ctrl.gait is not None
        traj = simulate(task, size, body, ctrl.gait.actions(n_steps, low, high), seed=seed, progress=progress)
    stride = max(1, math.ceil((traj.steps + 1) / max_frames))
    frames = render_frames(traj, stride=stride, caption=caption or ctrl.label, progress=progress)
    out = write_gif(frames, path, fps)
    notes = []
    if traj.terminated and traj.steps < n_steps:
        notes.append(f"the episode ended after {traj.steps} of {n_steps} steps")
    return RolloutResult(out, ctrl, traj.episode_return, traj.steps, len(frames), traj.meshes[traj.robot].matched,
                         notes)


def rollout_run(run: str | Path | RunData, rank: int = 1, out: str | Path = "rollout.gif", *, steps: int | None = None,
                fps: float = 25.0, progress: bool = True) -> tuple[RolloutResult, EvalRecord]:
    """Render the ``rank``-th best body of a run moving (:func:`rollout_gif`), under its kept policy if any.

    Returns the :class:`RolloutResult` and the evaluation record.
    """
    data = run if isinstance(run, RunData) else load_run(run)
    ranked = data.ranked()
    if rank < 1 or rank > len(ranked):
        raise ReportError(f"{data.path} has {len(ranked)} successful evaluation(s); --rank must be in 1..{len(ranked)}"
                          if ranked else f"{data.path} has no successful evaluation to roll out")
    rec = ranked[rank - 1]
    kept = Path(data.path) / "policies" / f"{rec.body_hash}.npz"
    policy = kept.read_bytes() if kept.is_file() else None
    if policy is not None:  # a damaged kept policy is named, before anything is simulated
        from autorobotist.evaluation.protocols.ppo import PolicyController

        try:
            PolicyController(policy)
        except ValueError as exc:
            raise ReportError(f"{kept}: {exc}") from None
    res = rollout_gif(Body.from_list(rec.body), data.task, data.size, out, protocol=rec.protocol, params=rec.params,
                      seed=rec.seed, details=rec.details, steps=steps, fps=fps, progress=progress, policy=policy)
    return res, rec
