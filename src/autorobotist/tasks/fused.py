"""A task's env step without gymnasium's wrapper layers, reproducing the upstream step bit for bit.

:func:`autorobotist.tasks.envs.make_env` returns EvoGym's env inside gymnasium's wrappers (order
enforcing, the passive checker, the time limit), and PPO adds its action offset and a timer: five
Python layers per step, each env stepped alone.  The upstream ``step`` then reads the robot's
positions twice (before and after the physics step, the first equal to the previous step's second),
goes through three Python layers per state read, and repeats the action clip that the action offset
already did.  :class:`FusedEnv` does the same arithmetic once, from the pieces its task's
:class:`~autorobotist.tasks.registry.StepSpec` names:

* the action: ``clip(a + offset, low, high)`` once (upstream clips again to [0.6, 1.6] and zeroes
  ``|a| < 1e-8``: both are identities on an already clipped action, NaN included);
* the state: each object's raw positions (and velocities) read once per step; the "before" positions
  are the previous step's "after" arrays (the simulator's history at the same time step);
* the observation and reward: the upstream expressions, in the upstream order, on the same arrays
  (``np.mean`` over the binding's column-major arrays, the ``× VOXEL_SIZE`` scaling where upstream
  applies it), so every float is the upstream one; package and Balancer rewards call the
  reward method upstream calls (the env's own, or the one above the class defining ``step``),
  which holds the task's parameters (thresholds, the 10×10 targets);
* the time limit: gymnasium's ``TimeLimit`` rule (truncated once ``max_episode_steps`` steps ran).

An env whose class resolves ``step`` to another function than the one the spec describes (a future
EvoGym, a new variant) is stepped through its own ``step``, still without the wrapper layers.  The
bitwise equality with the wrapped gymnasium env is tested per task and size on recorded actions
(``tests/tasks/test_fused.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from autorobotist.tasks.registry import StepSpec, get_task

VOXEL_SIZE = 0.1
"""EvoGym's ``BenchmarkBase.VOXEL_SIZE`` (checked against the env at construction)."""

UNSTABLE_MESSAGE = "SIMULATION UNSTABLE... TERMINATING"
"""What upstream prints when the simulator reports an unstable state (kept: same logs)."""


# ----- the pieces (upstream expressions, on raw binding arrays of shape (2, n)) ---------------
def vel_com_obs(raw_vel: np.ndarray) -> np.ndarray:
    """``BenchmarkBase.get_vel_com_obs``: mean raw velocity, then scaled; ``(2,)``."""
    m = np.mean(raw_vel, axis=1)
    return np.array([m[0], m[1]]) * VOXEL_SIZE


def rel_pos_obs(raw_pos: np.ndarray) -> np.ndarray:
    """``BenchmarkBase.get_relative_pos_obs``: positions minus their mean, flattened, scaled; ``(2n,)``."""
    m = np.mean(raw_pos, axis=1)
    return (raw_pos - np.array([m]).T).flatten() * VOXEL_SIZE


def floor_obs(raw_pos: np.ndarray, raw_terrain: np.ndarray, sight_dist: int, sight_range: float = 5) -> np.ndarray:
    """``BenchmarkBase.get_floor_obs`` for one terrain object: ``(2·sight_dist + 1,)``."""
    object_pos_com = np.mean(raw_pos, axis=1)
    terrain_pos = raw_terrain
    right_mask = terrain_pos[0, :] > (object_pos_com[0] - (sight_dist + 0.5))
    terrain_pos = terrain_pos[:, right_mask]
    left_mask = terrain_pos[0, :] < (object_pos_com[0] + (sight_dist + 0.5))
    terrain_pos = terrain_pos[:, left_mask]
    bot_mask = terrain_pos[1, :] < (object_pos_com[1])
    terrain_pos = terrain_pos[:, bot_mask]
    elevations = np.zeros(sight_dist * 2 + 1) - sight_range + object_pos_com[1]
    for i in range(-sight_dist, sight_dist + 1):
        less_than_mask = terrain_pos[0, :] > (object_pos_com[0] + (i - 0.5))
        greater_than_mask = terrain_pos[0, :] < (object_pos_com[0] + (i + 0.5))
        selected = terrain_pos[1, (less_than_mask & greater_than_mask)]
        if selected.size:  # upstream: try np.max(...) except: pass
            elevations[i + sight_dist] = np.max(selected)
    elevations = object_pos_com[1] - elevations
    elevations = np.clip(elevations, 0, sight_range)
    return elevations * VOXEL_SIZE


class _State:
    """One time step's reads: scaled robot positions ``(2, n)`` and, for package tasks, the package's."""

    __slots__ = ("package_pos", "robot_pos")

    def __init__(self, robot_pos: np.ndarray, package_pos: np.ndarray | None) -> None:
        self.robot_pos = robot_pos
        self.package_pos = package_pos


class FusedEnv:
    """One training or evaluation env of a task, stepped as its upstream ``step`` would be.

    ``env`` is what :func:`~autorobotist.tasks.envs.make_env` returned (kept, to close it);
    actions are in the policy's space, shifted by ``offset`` and clipped to the simulator's bounds.
    """

    def __init__(self, env: Any, task: str, offset: float = 0.0) -> None:
        self.wrapped = env
        self.env = env.unwrapped
        self.sim = self.env._sim
        self.offset = float(offset)
        box = self.env.action_space
        self.low = np.asarray(box.low, np.float64).copy()
        self.high = np.asarray(box.high, np.float64).copy()
        spec_limit = env.spec.max_episode_steps if env.spec is not None else None
        self.max_steps: int | None = int(spec_limit) if spec_limit is not None else None
        self.elapsed = 0
        spec: StepSpec | None = get_task(task).step
        if spec is not None and getattr(self.env, "VOXEL_SIZE", None) != VOXEL_SIZE:
            spec = None
        if spec is not None and getattr(type(self.env).step, "__qualname__", "") != spec.upstream_step:
            spec = None  # the class steps differently from what the spec describes: use its own step
        self.spec = spec
        # upstream's ``super().get_obs`` / ``super().get_reward`` resolve after the class owning ``step``
        owner = next(c for c in type(self.env).__mro__ if "step" in c.__dict__)
        self._above = super(owner, self.env)
        self._state: _State | None = None

    @property
    def fused(self) -> bool:
        """Whether this env steps through its task's pieces (else through the env's own ``step``)."""
        return self.spec is not None

    def _read(self) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray | None]:
        """Raw robot positions and velocities, raw package positions and velocities (``(2, k)``)."""
        t = self.sim.get_time()
        raw_pos = self.sim.object_pos_at_time(t, "robot")
        needs_vel = "vel_com" in self.spec.obs or self.spec.package
        raw_vel = self.sim.object_vel_at_time(t, "robot") if needs_vel else None
        if self.spec.package:
            pkg_pos, pkg_vel = self.sim.object_pos_at_time(t, "package"), self.sim.object_vel_at_time(t, "package")
            return raw_pos, raw_vel, pkg_pos, pkg_vel
        return raw_pos, raw_vel, None, None  # type: ignore[return-value]

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Reset the simulation (upstream ``reset``, which builds the first observation)."""
        obs, _ = self.env.reset(seed=seed)
        self.elapsed = 0
        if self.spec is not None:
            t = self.sim.get_time()
            package = self.sim.object_pos_at_time(t, "package") * VOXEL_SIZE if self.spec.package else None
            self._state = _State(self.sim.object_pos_at_time(t, "robot") * VOXEL_SIZE, package)
        return obs

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:
        """One step for the policy action ``(n_actuators,)``: ``(obs, reward, terminated, truncated)``."""
        a = np.clip(np.asarray(action, dtype=np.float64) + self.offset, self.low, self.high)
        if self.spec is None:
            obs, reward, terminated, truncated, _ = self.env.step(a)
        else:
            obs, reward, terminated = self._fused_step(a)
            truncated = False
        if self.max_steps is not None:
            self.elapsed += 1
            if self.elapsed >= self.max_steps:
                truncated = True
        return obs, reward, bool(terminated), bool(truncated)

    def _fused_step(self, a: np.ndarray) -> tuple[np.ndarray, Any, bool]:
        spec, sim, env = self.spec, self.sim, self.env
        before = self._state
        assert spec is not None and before is not None, "reset() before step()"
        sim.set_action("robot", a)
        done = sim.step()
        raw_pos, raw_vel, raw_pkg_pos, raw_pkg_vel = self._read()
        robot_pos = raw_pos * VOXEL_SIZE
        package_pos = raw_pkg_pos * VOXEL_SIZE if raw_pkg_pos is not None else None

        parts = []
        for piece in spec.obs:
            if piece == "vel_com":
                parts.append(vel_com_obs(raw_vel))
            elif piece == "rel_pos":
                parts.append(rel_pos_obs(raw_pos))
            elif piece == "ort":
                parts.append(np.array([sim.object_orientation_at_time(sim.get_time(), "robot")]))
            elif piece == "package":
                robot_vel, package_vel = raw_vel * VOXEL_SIZE, raw_pkg_vel * VOXEL_SIZE
                parts.append(self._above.get_obs(robot_pos, robot_vel, package_pos, package_vel))
            elif piece == "floor":
                ground = sim.object_pos_at_time(sim.get_time(), "ground")
                parts.append(floor_obs(raw_pos, ground, spec.sight))
            else:
                raise ValueError(f"unknown observation piece {piece!r}")
        obs = np.concatenate(parts)

        if spec.reward in ("dx", "dy", "jump"):
            com_1 = np.mean(before.robot_pos, 1)
            com_2 = np.mean(robot_pos, 1)
            if spec.reward == "dx":
                reward = com_2[0] - com_1[0]
            elif spec.reward == "dy":
                reward = com_2[1] - com_1[1]
            else:
                reward = (com_2[1] - com_1[1]) * 10 - abs(com_2[0] - com_1[0]) * 5
        elif spec.reward == "env":
            reward = env.get_reward(before.robot_pos, robot_pos)
        elif spec.reward == "carry":
            reward = env.get_reward_carry(before.package_pos, package_pos, before.robot_pos, robot_pos)
        elif spec.reward == "push":
            reward = self._above.get_reward(before.package_pos, package_pos, before.robot_pos, robot_pos)
        else:
            raise ValueError(f"unknown reward piece {spec.reward!r}")
        if done:
            print(UNSTABLE_MESSAGE)
            reward -= 3.0
        if spec.goal is not None:
            axis, voxels = spec.goal
            if np.mean(robot_pos, 1)[axis] > voxels * VOXEL_SIZE:
                done = True
                reward += 1.0
        self._state = _State(robot_pos, package_pos)
        return obs, reward, done

    def close(self) -> None:
        self.wrapped.close()


__all__ = ["FusedEnv", "floor_obs", "rel_pos_obs", "vel_com_obs"]
