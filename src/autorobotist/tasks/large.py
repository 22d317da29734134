"""The 10×10 task variants, registered with gymnasium as ``"<name>-10x10"``.

Importing this module registers the upstream 5×5 ids (by importing :mod:`evogym.envs`) and our seven
10×10 ids; importing it again, or calling :func:`register` again, changes nothing.

Every variant keeps the upstream reward, observation, episode length and objects.  The geometry follows
one rule wherever the robot sits on flat ground: the robot's 5×5 slot (bottom-left corner kept) grows to
10×10 by inserting 5 columns at its right edge and 5 rows at its top, so everything to its right or above
it moves by 5 cells and keeps its distance to the robot's leading (right) and top edges:

* Walker, BridgeWalker, Jumper: the upstream world already has room; the upstream class is registered
  unchanged under the new id.
* Carrier: the package is raised by 5 rows and moved right by 5 columns (it rests on the robot's top,
  flush with its right edge, as upstream); ``thresh_height`` is scaled (see :class:`Carrier10x10`).
* Climber: the channel between the two walls is widened from 5 to 10 voxels.
* Pusher: the package is moved right by 5 columns (still 2 empty cells in front of the robot).
* Balancer: the arena is unchanged (a 10×10 block fits on the pole); the robot is placed so that it
  is centred on the pole as upstream, and the reward's height target is scaled
  (see :class:`Balancer10x10`).

The layout files in ``tasks/layouts/`` are generated from EvoGym's ``sim_files`` by
:func:`build_layouts`; regenerate them with ``python -m autorobotist.tasks.large``.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

with warnings.catch_warnings():
    # evogym.envs.base imports pkg_resources, which warns on import; the warning is not actionable here.
    warnings.filterwarnings("ignore", message="pkg_resources is deprecated", category=UserWarning)
    import evogym.envs  # noqa: F401  (registers the upstream 5x5 ids)
    from evogym import EvoWorld
    from evogym.envs.balance import Balance
    from evogym.envs.base import BenchmarkBase
    from evogym.envs.climb import Climb0, ClimbBase
    from evogym.envs.manipulate import CarrySmallRect, PackageBase, PushSmallRect

from autorobotist.tasks.registry import TASKS

SIZE = 10
"""Side of the robot grid these variants are built for."""

UPSTREAM_SIZE = 5
"""Side of the robot grid the upstream layouts were designed for."""

GROW = SIZE - UPSTREAM_SIZE
"""Cells inserted to the right of and above the robot's upstream slot."""

LAYOUT_DIR = Path(__file__).with_name("layouts")
"""Folder of the generated 10×10 world files (package data ``tasks/layouts/*.json``)."""

UPSTREAM_DIR = Path(BenchmarkBase.DATA_PATH)
"""EvoGym's ``envs/sim_files`` folder."""

CARRIER_THRESH_VOXELS = 2.0 + SIZE / UPSTREAM_SIZE
"""Carrier package-drop threshold in voxels: ``2 + H/5`` for robot height H (3 upstream, 4 here)."""

BALANCER_ROBOT_X = 12
"""Balancer: left column of the 10×10 robot; its centre (x = 17 voxels) lies on the reward's x target."""

BALANCER_Y_TARGET_VOXELS = 3.0 + 0.4 * SIZE
"""Balancer: reward height target in voxels, ``pole top + 0.4·H`` (5.0 upstream, 7.0 here)."""

_BALANCER_UPSTREAM_Y_TARGET_VOXELS = 5.0

LAYOUT_NOTES: dict[str, str] = {
    "Walker-v0": (
        "unchanged: upstream WalkingFlat world and class; flat ground, the 10x10 robot starts at (1, 1) "
        "as the 5x5 one does"
    ),
    "BridgeWalker-v0": (
        "unchanged: upstream SoftBridge world and class; the 10x10 robot starts on the bridge at (2, 5) "
        "as the 5x5 one does"
    ),
    "Balancer-v0": (
        f"upstream arena; robot placed at x={BALANCER_ROBOT_X} (not 15) so it is centred on the pole "
        "(within half a voxel) as upstream; reward height target scaled to pole top + 0.4*H "
        f"({_BALANCER_UPSTREAM_Y_TARGET_VOXELS:g} -> {BALANCER_Y_TARGET_VOXELS:g} voxels): kept at 5, the "
        "height term would pay a 10-tall robot for falling off the pole"
    ),
    "Carrier-v0": (
        f"package raised {GROW} rows and moved {GROW} columns right so it rests on the 10x10 robot's top, "
        f"flush with its right edge as upstream; thresh_height scaled to 2 + H/5 "
        f"(3 -> {CARRIER_THRESH_VOXELS:g} voxels): the package is penalised over the last fifth of a fall "
        "from the robot's top to the ground"
    ),
    "Climber-v0": (
        f"channel between the walls widened from {UPSTREAM_SIZE} to {SIZE} voxels, snug around the robot "
        "as upstream; wall height and goal height (86 voxels) unchanged"
    ),
    "Jumper-v0": "unchanged: upstream StationaryJump world and class; the 10x10 robot fits at (32, 1)",
    "Pusher-v0": (
        f"package moved {GROW} columns right so it still lies 2 empty cells in front of the robot's right "
        "edge; thresh_height stays 0"
    ),
}
"""Per canonical task name: what the 10×10 variant changes relative to upstream, and why."""


# ----- layout generation -------------------------------------------------------------------------
Cells = dict[tuple[int, int], int]
"""One world object: ``(x, y) -> voxel type``, y counted upwards from the bottom row."""


def _read_world(path: Path) -> tuple[int, int, dict[str, Cells]]:
    """Read an EvoGym world file into ``(width, height, {object name: cells})``."""
    state = json.loads(path.read_text())
    width = int(state["grid_width"])
    objects: dict[str, Cells] = {}
    for name, obj in state["objects"].items():
        pairs = zip(obj["indices"], obj["types"], strict=True)
        objects[name] = {(i % width, i // width): int(t) for i, t in pairs}
    return width, int(state["grid_height"]), objects


def _world_json(objects: dict[str, Cells], min_width: int = 1, min_height: int = 1) -> dict[str, Any]:
    """Encode objects as an EvoGym world file; neighbours are the 4-adjacent cells of the same object.

    The grid is the bounding box of all cells, at least ``min_width``×``min_height``.
    """
    width = max([min_width, *(x + 1 for cells in objects.values() for x, _ in cells)])
    height = max([min_height, *(y + 1 for cells in objects.values() for _, y in cells)])
    out: dict[str, Any] = {"grid_width": width, "grid_height": height, "objects": {}}
    for name, cells in objects.items():
        order = sorted(cells, key=lambda c: c[1] * width + c[0])
        neighbors = {
            str(y * width + x): sorted(
                yy * width + xx
                for xx, yy in ((x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1))
                if (xx, yy) in cells
            )
            for x, y in order
        }
        out["objects"][name] = {
            "indices": [y * width + x for x, y in order],
            "types": [cells[c] for c in order],
            "neighbors": neighbors,
        }
    return out


def _moved(cells: Cells, dx: int, dy: int) -> Cells:
    return {(x + dx, y + dy): t for (x, y), t in cells.items()}


def _widened(cells: Cells, at_x: int, k: int) -> Cells:
    """Insert ``k`` copies of column ``at_x - 1`` before column ``at_x`` (columns ≥ ``at_x`` move right)."""
    out = {((x + k) if x >= at_x else x, y): t for (x, y), t in cells.items()}
    for (x, y), t in cells.items():
        if x == at_x - 1:
            out.update({(x + 1 + i, y): t for i in range(k)})
    return out


def build_layouts(upstream_dir: Path = UPSTREAM_DIR) -> dict[str, dict[str, Any]]:
    """The 10×10 world files, ``{file name: JSON object}``, derived from EvoGym's upstream files."""
    layouts: dict[str, dict[str, Any]] = {}

    # Carrier: package (upstream x 3-5, y 6-7, on a 5x5 robot at x 1-5, y 1-5) -> x 8-10, y 11-12.
    _, h, objs = _read_world(upstream_dir / "Carrier-v0.json")
    objs["package"] = _moved(objs["package"], GROW, GROW)
    layouts["Carrier-v0-10x10.json"] = _world_json(objs, min_height=h)

    # Climber: walls at x 0 and 6 around a 5-wide channel -> walls at x 0 and 11, channel 10 wide.
    w, h, objs = _read_world(upstream_dir / "Climber-v0.json")
    objs["pipe"] = _widened(objs["pipe"], w - 1, GROW)
    layouts["Climber-v0-10x10.json"] = _world_json(objs, min_height=h)

    # Pusher: package upstream at x 8-10 (2 empty cells after the robot's x 1-5) -> x 13-15.
    w, h, objs = _read_world(upstream_dir / "Pusher-v0.json")
    objs["package"] = _moved(objs["package"], GROW, 0)
    layouts["Pusher-v0-10x10.json"] = _world_json(objs, min_width=w, min_height=h)
    return layouts


def write_layouts(out_dir: Path = LAYOUT_DIR) -> list[Path]:
    """Write :func:`build_layouts` into ``out_dir``; returns the written paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, state in build_layouts().items():
        path = out_dir / name
        path.write_text(json.dumps(state, indent=1) + "\n")
        paths.append(path)
    return paths


# ----- environments ------------------------------------------------------------------------------
def _world(layout: Path, body: np.ndarray, connections: np.ndarray | None, x: int, y: int) -> EvoWorld:
    """Load a world file and add the ``(n, n)`` robot ``body`` with its bottom-left voxel at ``(x, y)``."""
    world = EvoWorld.from_json(os.fspath(layout))
    world.add_from_array("robot", body, x, y, connections=connections)
    return world


def _set_spaces(env: BenchmarkBase, n_task_obs: int) -> None:
    """Upstream action space (one target length in [0.6, 1.6] per actuator) and observation space
    (``n_task_obs`` task values followed by the ``2·k`` robot point coordinates)."""
    num_actuators = env.get_actuator_indices("robot").size
    num_robot_points = env.object_pos_at_time(env.get_time(), "robot").size
    env.action_space = spaces.Box(low=0.6, high=1.6, shape=(num_actuators,), dtype=float)
    env.observation_space = spaces.Box(
        low=-100.0, high=100.0, shape=(n_task_obs + num_robot_points,), dtype=float
    )


class Carrier10x10(CarrySmallRect):
    """Carrier-v0 for 10×10 robots: layout ``Carrier-v0-10x10.json``, robot at (1, 1).

    Upstream ``thresh_height`` is 3 voxels for a 5-tall robot: the package's centre rests at H + 2 voxels
    on the robot's top and at 2 on the ground, and the drop penalty applies below 2 + H/5, i.e. over the
    last fifth of the fall (the package's bottom within H/5 of the ground).  Here H = 10, so
    ``thresh_height`` is :data:`CARRIER_THRESH_VOXELS` = 4 voxels.  Step and reward are upstream's.
    """

    def __init__(
        self,
        body: np.ndarray,
        connections: np.ndarray | None = None,
        render_mode: str | None = None,
        render_options: dict[str, Any] | None = None,
    ) -> None:
        self.world = _world(LAYOUT_DIR / "Carrier-v0-10x10.json", body, connections, 1, 1)
        PackageBase.__init__(self, world=self.world, render_mode=render_mode, render_options=render_options)
        _set_spaces(self, 6)
        self.thresh_height = CARRIER_THRESH_VOXELS * self.VOXEL_SIZE


class Climber10x10(Climb0):
    """Climber-v0 for 10×10 robots: layout ``Climber-v0-10x10.json`` (10-wide channel), robot at (1, 1).

    The goal height (86 voxels) and the step and reward are upstream's.
    """

    def __init__(
        self,
        body: np.ndarray,
        connections: np.ndarray | None = None,
        render_mode: str | None = None,
        render_options: dict[str, Any] | None = None,
    ) -> None:
        self.world = _world(LAYOUT_DIR / "Climber-v0-10x10.json", body, connections, 1, 1)
        ClimbBase.__init__(self, world=self.world, render_mode=render_mode, render_options=render_options)
        _set_spaces(self, 2)


class Pusher10x10(PushSmallRect):
    """Pusher-v0 for 10×10 robots: layout ``Pusher-v0-10x10.json``, robot at (1, 1).

    The package lies 2 empty cells in front of the robot's right edge, as upstream.

    ``thresh_height`` stays 0 (never reached); step and reward are upstream's.
    """

    def __init__(
        self,
        body: np.ndarray,
        connections: np.ndarray | None = None,
        render_mode: str | None = None,
        render_options: dict[str, Any] | None = None,
    ) -> None:
        self.world = _world(LAYOUT_DIR / "Pusher-v0-10x10.json", body, connections, 1, 1)
        PackageBase.__init__(self, world=self.world, render_mode=render_mode, render_options=render_options)
        _set_spaces(self, 6)
        self.thresh_height = 0.0 * self.VOXEL_SIZE


class Balancer10x10(Balance):
    """Balancer-v0 for 10×10 robots: upstream arena, robot at (:data:`BALANCER_ROBOT_X`, 3).

    Upstream the 5×5 robot (x 15-19) is centred on the one-voxel pole (x 17) and the reward's x target
    (17 voxels) is half a voxel left of the pole's centre; the 10×10 robot at x 12-21 has its centre on
    that target.  The reward's height target is 5 voxels upstream, pole top (3) + 0.4·H, a tenth of the
    robot's height below its resting centre; with H = 10 it becomes :data:`BALANCER_Y_TARGET_VOXELS` = 7
    (kept at 5 the height term would reward a 10-tall robot for falling off the pole).  The upstream
    reward code is reused on positions shifted down by the difference.  ``get_obs`` is not used by
    upstream ``step`` and is left as is.
    """

    def __init__(
        self,
        body: np.ndarray,
        connections: np.ndarray | None = None,
        render_mode: str | None = None,
        render_options: dict[str, Any] | None = None,
    ) -> None:
        self.world = _world(UPSTREAM_DIR / "Balancer-v0.json", body, connections, BALANCER_ROBOT_X, 3)
        BenchmarkBase.__init__(self, world=self.world, render_mode=render_mode, render_options=render_options)
        _set_spaces(self, 1)
        dy = (BALANCER_Y_TARGET_VOXELS - _BALANCER_UPSTREAM_Y_TARGET_VOXELS) * self.VOXEL_SIZE
        self._reward_shift = np.array([[0.0], [dy]])

    def get_reward(self, pos_init: np.ndarray, pos_final: np.ndarray) -> float:
        """Upstream reward with the height target at :data:`BALANCER_Y_TARGET_VOXELS`; ``(2, k)`` points."""
        return super().get_reward(pos_init - self._reward_shift, pos_final - self._reward_shift)


# ----- registration ------------------------------------------------------------------------------
_MODULE = "autorobotist.tasks.large"  # not __name__: that is "__main__" under ``python -m``
ENTRY_POINTS: dict[str, str] = {
    "Walker-v0": "evogym.envs.walk:WalkingFlat",
    "BridgeWalker-v0": "evogym.envs.walk:SoftBridge",
    "Balancer-v0": f"{_MODULE}:Balancer10x10",
    "Carrier-v0": f"{_MODULE}:Carrier10x10",
    "Climber-v0": f"{_MODULE}:Climber10x10",
    "Jumper-v0": "evogym.envs.jump:StationaryJump",
    "Pusher-v0": f"{_MODULE}:Pusher10x10",
}
"""Canonical task name → gymnasium entry point of its 10×10 variant."""


def register() -> list[str]:
    """Register every 10×10 id not yet registered (idempotent); returns the ids registered now."""
    new = []
    for name, entry_point in ENTRY_POINTS.items():
        env_id = TASKS[name].env_id(SIZE)
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point=entry_point, max_episode_steps=TASKS[name].episode_steps)
        new.append(env_id)
    return new


register()

if __name__ == "__main__":
    for written in write_layouts():
        print(written)
