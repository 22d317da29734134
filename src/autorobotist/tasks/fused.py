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

Where the patched simulator has its C++ half (``evogym.simulator_cpp.FusedStepper``, added by
``scripts/evogym_patch/FusedStep.cpp``), the action clip, the simulator step, the state reads and
the observation (every piece below) are one C++ call reproducing the numpy expressions below
(``np.mean`` of a column-major ``(2, n)`` array sums each row left to right from ``+0.0``); the
reward stays here, from the centres it returns (for a reward that shifts the positions first, the
10×10 Balancer's, the centres of the shifted positions: :data:`SHIFTED_REWARDS`).  The Python pieces
serve the rest (an env's own reward or observation method; the stock simulator) and
``AUTOROBOTIST_FUSED_STEP=python`` (to compare the two: both give the same bits).

An env whose class resolves ``step`` to another function than the one the spec describes (a future
EvoGym, a new variant) is stepped through its own ``step``, still without the wrapper layers.  The
bitwise equality with the wrapped gymnasium env is tested per task and size on recorded actions,
for both halves (``tests/tasks/test_fused.py``).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from autorobotist.tasks.registry import StepSpec, get_task

VOXEL_SIZE = 0.1
"""EvoGym's ``BenchmarkBase.VOXEL_SIZE`` (checked against the env at construction)."""

UNSTABLE_MESSAGE = "SIMULATION UNSTABLE... TERMINATING"
"""What upstream prints when the simulator reports an unstable state (kept: same logs)."""

STEP_VAR = "AUTOROBOTIST_FUSED_STEP"
"""Environment variable choosing the fused step's half: ``native`` (default: the C++ half where the
simulator has it) or ``python`` (the numpy pieces only).  Both give the same bits; it is read when
an env is built, so worker processes inherit it."""
STEP_CHOICES = ("native", "python")

NATIVE_PIECES = {"vel_com": 1, "ort": 2, "rel_pos": 3, "package": 4, "floor": 5}
"""Observation pieces the C++ half builds, with its codes (``FusedStep.cpp``'s ``Piece``)."""


def step_choice() -> str:
    """``$AUTOROBOTIST_FUSED_STEP`` (``"native"`` when unset); ValueError for anything else."""
    value = os.environ.get(STEP_VAR, "").strip().lower() or "native"
    if value not in STEP_CHOICES:
        raise ValueError(f"{STEP_VAR} must be one of {', '.join(STEP_CHOICES)}, got {os.environ[STEP_VAR]!r}")
    return value


# ----- the pieces (upstream expressions, on raw binding arrays of shape (2, n)) ---------------
def mean_rows(x: np.ndarray) -> np.ndarray:
    """``np.mean(x, axis=1)`` bit for bit (numpy's own steps: ``add.reduce`` then a true divide by
    the count), without its Python layers; ``x`` ``(2, n)`` float64 → ``(2,)``."""
    return np.add.reduce(x, 1) / x.shape[1]


def vel_com_obs(raw_vel: np.ndarray) -> np.ndarray:
    """``BenchmarkBase.get_vel_com_obs``: mean raw velocity, then scaled; ``(2,)``."""
    m = mean_rows(raw_vel)
    return np.array([m[0], m[1]]) * VOXEL_SIZE


def rel_pos_obs(raw_pos: np.ndarray) -> np.ndarray:
    """``BenchmarkBase.get_relative_pos_obs``: positions minus their mean, flattened, scaled; ``(2n,)``."""
    m = mean_rows(raw_pos)
    return (raw_pos - np.array([m]).T).flatten() * VOXEL_SIZE


def floor_obs(raw_pos: np.ndarray, raw_terrain: np.ndarray, sight_dist: int, sight_range: float = 5) -> np.ndarray:
    """``BenchmarkBase.get_floor_obs`` for one terrain object: ``(2·sight_dist + 1,)``."""
    object_pos_com = mean_rows(raw_pos)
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


def package_obs(robot_com: np.ndarray, robot_vel: np.ndarray, package_com: np.ndarray,
                package_vel: np.ndarray) -> np.ndarray:
    """``PackageBase.get_obs`` from the centres (scaled positions' means) and scaled velocities: ``(6,)``."""
    rv, bv = mean_rows(robot_vel), mean_rows(package_vel)
    return np.array([rv[0], rv[1], package_com[0] - robot_com[0], package_com[1] - robot_com[1], bv[0], bv[1]])


def carry_reward(pkg_i: np.ndarray, pkg_f: np.ndarray, rob_i: np.ndarray, rob_f: np.ndarray,
                 thresh_height: float) -> Any:
    """``CarrySmallRect.get_reward_carry`` from the package and robot centres before / after."""
    reward = (pkg_f[0] - pkg_i[0]) * 0.5
    reward += (rob_f[0] - rob_i[0]) * 0.5
    if pkg_f[1] < thresh_height:
        reward += 10 * (pkg_f[1] - pkg_i[1])
    return reward


def push_reward(pkg_i: np.ndarray, pkg_f: np.ndarray, rob_i: np.ndarray, rob_f: np.ndarray,
                thresh_height: float) -> Any:
    """``PackageBase.get_reward`` (Pusher) from the package and robot centres before / after."""
    reward = (pkg_f[0] - pkg_i[0]) * 0.75
    reward += (rob_f[0] - rob_i[0]) * 0.5
    reward += abs(rob_i[0] - pkg_i[0]) - abs(rob_f[0] - pkg_f[0])
    if pkg_f[1] < thresh_height:
        reward += 10 * (pkg_f[1] - pkg_i[1])
    return reward


def balance_reward(com_i: np.ndarray, com_f: np.ndarray) -> Any:
    """``Balance.get_reward`` from the robot centre before / after."""
    reward = abs(17 * VOXEL_SIZE - com_i[0]) - abs(17 * VOXEL_SIZE - com_f[0])
    reward += (abs(5.0 * VOXEL_SIZE - com_i[1]) - abs(5.0 * VOXEL_SIZE - com_f[1]))
    return reward


def piece_reward(kind: str, com_1: Any, com_2: Any, package_1: Any, package_2: Any, thresh_height: Any) -> Any:
    """The reward piece ``kind`` from the robot centres before / after (``(2,)``) and, for ``"carry"`` /
    ``"push"``, the package centres and the env's ``thresh_height``: the upstream expressions."""
    if kind == "dx":
        return com_2[0] - com_1[0]
    if kind == "dy":
        return com_2[1] - com_1[1]
    if kind == "jump":
        return (com_2[1] - com_1[1]) * 10 - abs(com_2[0] - com_1[0]) * 5
    if kind == "env":
        return balance_reward(com_1, com_2)
    if kind in ("carry", "push"):
        formula = carry_reward if kind == "carry" else push_reward
        return formula(package_1, package_2, com_1, com_2, thresh_height)
    raise ValueError(f"unknown reward piece {kind!r}")


def _episode_end(spec: StepSpec, reward: Any, done: bool, com: Any) -> tuple[Any, bool]:
    """Upstream's end of ``step``: −3 (and its message) when the simulator was unstable, +1 and the end
    when the robot centre ``com`` passed the goal line."""
    if done:
        print(UNSTABLE_MESSAGE)
        reward -= 3.0
    if spec.goal is not None:
        axis, voxels = spec.goal
        if com[axis] > voxels * VOXEL_SIZE:
            done = True
            reward += 1.0
    return reward, done


UPSTREAM_REWARDS: dict[str, str] = {
    "env": "Balance.get_reward",
    "carry": "CarrySmallRect.get_reward_carry",
    "push": "PackageBase.get_reward",
}
"""The upstream reward method each method-backed reward piece reproduces from the centres; an env
that resolves it to another function (the 10×10 Balancer's shifted target) gets its own method called
on the positions instead (the Python half), or, where :data:`SHIFTED_REWARDS` describes it, the
piece's formula on the centres of the shifted positions (the C++ half)."""

SHIFTED_REWARDS: dict[str, str] = {"Balancer10x10.get_reward": "_reward_shift"}
"""Reward methods that are their piece's upstream method on the robot's positions minus an env
attribute (its name here; a ``(2, 1)`` array): the C++ half returns the centre of the shifted
positions (``np.mean(pos - shift, 1)``, state slots 4 and 5), from which the piece's formula gives the
method's reward bit for bit (tested in ``tests/tasks/test_fused.py``)."""

NATIVE_SHIFT_VERSION = 2
"""``evogym.simulator_cpp.AUTOROBOTIST_FUSED_STEP`` from which the C++ half takes a reward shift."""


class _State:
    """One time step's reads: scaled robot positions ``(2, n)`` and their centre ``(2,)``; for package
    tasks the package's."""

    __slots__ = ("package_com", "package_pos", "robot_com", "robot_pos")

    def __init__(self, robot_pos: np.ndarray, package_pos: np.ndarray | None) -> None:
        self.robot_pos = robot_pos
        self.robot_com = mean_rows(robot_pos)
        self.package_pos = package_pos
        self.package_com = mean_rows(package_pos) if package_pos is not None else None


class FusedEnv:
    """One training or evaluation env of a task, stepped as its upstream ``step`` would be.

    ``env`` is what :func:`~autorobotist.tasks.envs.make_env` returned (kept, to close it);
    actions are in the policy's space, shifted by ``offset`` and clipped to the simulator's bounds.
    """

    def __init__(self, env: Any, task: str, offset: float = 0.0) -> None:
        self.wrapped = env
        self.env = env.unwrapped
        self.sim = self.env._sim
        self._bind_simulator()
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
        self._needs_vel = spec is not None and ("vel_com" in spec.obs or spec.package)
        # upstream's ``super().get_obs`` / ``super().get_reward`` resolve after the class owning ``step``
        owner = next(c for c in type(self.env).__mro__ if "step" in c.__dict__)
        self._above = super(owner, self.env)
        self._reward_method: Any = None  # None: the piece's formula on the cached centres
        self._reward_shift: list[float] | None = None  # the C++ half's shift for that method (SHIFTED_REWARDS)
        if spec is not None and spec.reward in UPSTREAM_REWARDS:
            holder = self._above if spec.reward == "push" else self.env
            name = "get_reward_carry" if spec.reward == "carry" else "get_reward"
            method = getattr(holder, name)
            qualname = getattr(method, "__qualname__", "")
            if qualname != UPSTREAM_REWARDS[spec.reward]:
                self._reward_method = method
                if qualname in SHIFTED_REWARDS and spec.reward == "env":
                    shift = np.asarray(getattr(self.env, SHIFTED_REWARDS[qualname]), np.float64)
                    if shift.shape == (2, 1):
                        self._reward_shift = shift[:, 0].tolist()
        self._package_obs_method: Any = None  # None: package_obs on the cached centres
        if spec is not None and "package" in spec.obs:
            method = self._above.get_obs
            if getattr(method, "__qualname__", "") != "PackageBase.get_obs":
                self._package_obs_method = method
        self._state: _State | None = None
        self._thresh_height: Any = getattr(self.env, "thresh_height", None)  # package rewards' parameter, set once
        self._stepper: Any = self._native_stepper()
        self._centres: list[float] = []  # the native half's last centres: robot x, y, package x, y (, shifted robot)

    @property
    def fused(self) -> bool:
        """Whether this env steps through its task's pieces (else through the env's own ``step``)."""
        return self.spec is not None

    @property
    def native(self) -> bool:
        """Whether this env's fused step runs in the simulator's C++ half."""
        return self._stepper is not None

    def _native_stepper(self) -> Any:
        """The C++ half for this env, or None where a piece, the reward or the simulator needs Python."""
        spec = self.spec
        if spec is None or step_choice() != "native" or not self._direct:
            return None
        if self._reward_method is not None and self._reward_shift is None:
            return None
        if self._package_obs_method is not None or any(piece not in NATIVE_PIECES for piece in spec.obs):
            return None
        import evogym.simulator_cpp as cpp  # the stock extension (AUTOROBOTIST_SIMULATOR=stock) has no half

        cls = getattr(cpp, "FusedStepper", None)
        if cls is None:
            return None
        shift: list[float] = []
        if self._reward_shift is not None:
            if getattr(cpp, "AUTOROBOTIST_FUSED_STEP", 1) < NATIVE_SHIFT_VERSION:
                return None  # an older wheel: its half takes no shift (setup.sh rebuilds it)
            shift = self._reward_shift
        import evogym.sim as evosim

        stepper = cls(self.sim, [NATIVE_PIECES[p] for p in spec.obs], self._indices.astype(np.float64),
                      self.low, self.high, self.offset, evosim.EvoSim.VOXEL_SIZE, VOXEL_SIZE, spec.sight,
                      *([shift] if shift else []))
        self._native_obs = stepper.obs()  # (obs_dim,) float64, rewritten by every step
        # (4,) or (6,) float64: robot centre, package centre and (version 2) the shifted robot centre
        self._native_state = stepper.state()
        return stepper

    def _bind_simulator(self) -> None:
        """Reads and ``set_action`` straight on the C++ ``Sim`` base of EvoGym's ``EvoSim`` where the sim
        is exactly an ``EvoSim``: the same calls its Python methods make after their argument checks
        (raw reads are the C++ arrays divided by ``EvoSim.VOXEL_SIZE``; the action goes as the
        ``(n, 2)`` float64 array of actuator index and target that ``EvoSim.set_action`` stacks)."""
        import evogym.sim as evosim

        sim = self.sim
        self._direct = type(sim) is evosim.EvoSim
        if not self._direct:
            self._pos, self._vel = sim.object_pos_at_time, sim.object_vel_at_time
            self._ort, self._set_action = sim.object_orientation_at_time, sim.set_action
            return
        base, scale = evosim.Sim, evosim.EvoSim.VOXEL_SIZE
        self._pos = lambda t, name: base.object_pos_at_time(sim, t, name) / scale
        self._vel = lambda t, name: base.object_vel_at_time(sim, t, name) / scale
        self._ort = lambda t, name: base.object_orientation_at_time(sim, t, name)
        indices = sim.get_actuator_indices("robot")
        self._indices = indices
        action_buf = np.stack((indices, np.zeros(indices.shape[0])), axis=1)

        def set_action(name: str, action: np.ndarray) -> None:
            flat = action.flatten()
            if flat.shape != indices.shape:
                raise ValueError(f"expected action with {len(indices)} values but got {len(flat)} for {name}")
            action_buf[:, 1] = flat
            base.set_action(sim, name, action_buf)

        self._set_action = set_action

    def _read(self) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray | None]:
        """Raw robot positions and velocities, raw package positions and velocities (``(2, k)``)."""
        t = self.sim.get_time()
        raw_pos = self._pos(t, "robot")
        raw_vel = self._vel(t, "robot") if self._needs_vel else None
        if self.spec.package:
            return raw_pos, raw_vel, self._pos(t, "package"), self._vel(t, "package")
        return raw_pos, raw_vel, None, None  # type: ignore[return-value]

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Reset the simulation (upstream ``reset``, which builds the first observation)."""
        obs, _ = self.env.reset(seed=seed)
        self.elapsed = 0
        if self._stepper is not None:
            self._stepper.read_state()
            self._centres = self._native_state.tolist()
        elif self.spec is not None:
            t = self.sim.get_time()
            package = self.sim.object_pos_at_time(t, "package") * VOXEL_SIZE if self.spec.package else None
            self._state = _State(self.sim.object_pos_at_time(t, "robot") * VOXEL_SIZE, package)
        return obs

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:
        """One step for the policy action ``(n_actuators,)``: ``(obs, reward, terminated, truncated)``."""
        truncated = False
        if self._stepper is not None:
            obs, reward, terminated = self._native_step(action)
        else:
            a = np.asarray(action, dtype=np.float64)
            if a.size != self.low.shape[0]:  # as set_action words it (the clip would fail on the shapes)
                raise ValueError(f"expected action with {self.low.shape[0]} values but got {a.size} for robot")
            a = np.clip(a + self.offset, self.low, self.high)
            if self.spec is None:
                obs, reward, terminated, truncated, _ = self.env.step(a)
            else:
                obs, reward, terminated = self._fused_step(a)
        if self.max_steps is not None:
            self.elapsed += 1
            if self.elapsed >= self.max_steps:
                truncated = True
        return obs, reward, bool(terminated), bool(truncated)

    def _fused_step(self, a: np.ndarray) -> tuple[np.ndarray, Any, bool]:
        spec, sim = self.spec, self.sim
        before = self._state
        assert spec is not None and before is not None, "reset() before step()"
        self._set_action("robot", a)
        done = sim.step()
        raw_pos, raw_vel, raw_pkg_pos, raw_pkg_vel = self._read()
        now = _State(raw_pos * VOXEL_SIZE, raw_pkg_pos * VOXEL_SIZE if raw_pkg_pos is not None else None)

        parts = []
        for piece in spec.obs:
            if piece == "vel_com":
                parts.append(vel_com_obs(raw_vel))
            elif piece == "rel_pos":
                parts.append(rel_pos_obs(raw_pos))
            elif piece == "ort":
                parts.append(np.array([self._ort(sim.get_time(), "robot")]))
            elif piece == "package":
                robot_vel, package_vel = raw_vel * VOXEL_SIZE, raw_pkg_vel * VOXEL_SIZE
                if self._package_obs_method is not None:
                    parts.append(self._package_obs_method(now.robot_pos, robot_vel, now.package_pos, package_vel))
                else:
                    parts.append(package_obs(now.robot_com, robot_vel, now.package_com, package_vel))
            elif piece == "floor":
                ground = self._pos(sim.get_time(), "ground")
                parts.append(floor_obs(raw_pos, ground, spec.sight))
            else:
                raise ValueError(f"unknown observation piece {piece!r}")
        obs = np.concatenate(parts)

        com_1, com_2 = before.robot_com, now.robot_com
        kind, method = spec.reward, self._reward_method
        if method is not None and kind == "env":
            reward = method(before.robot_pos, now.robot_pos)
        elif method is not None and kind in ("carry", "push"):
            reward = method(before.package_pos, now.package_pos, before.robot_pos, now.robot_pos)
        else:
            reward = piece_reward(kind, com_1, com_2, before.package_com, now.package_com,
                                  self._thresh_height)
        reward, done = _episode_end(spec, reward, done, com_2)
        self._state = now
        return obs, reward, done

    def _native_step(self, action: np.ndarray) -> tuple[np.ndarray, Any, bool]:
        """:meth:`_fused_step` with its action, physics, reads and observation in one C++ call; the
        reward from the centres, as there (float64 scalars, same operations)."""
        spec = self.spec
        assert spec is not None and self._centres, "reset() before step()"
        done = self._stepper.step(action)
        obs = self._native_obs.copy()
        before, now = self._centres, self._native_state.tolist()
        self._centres = now
        if self._reward_shift is not None:  # the method's reward: the piece's formula on the shifted centres
            reward = piece_reward(spec.reward, before[4:6], now[4:6], None, None, self._thresh_height)
        else:
            reward = piece_reward(spec.reward, before, now, before[2:4], now[2:4], self._thresh_height)
        reward, done = _episode_end(spec, reward, done, now)
        return obs, np.float64(reward), done

    def close(self) -> None:
        self.wrapped.close()


__all__ = ["FusedEnv", "balance_reward", "carry_reward", "floor_obs", "mean_rows", "package_obs", "piece_reward",
           "push_reward", "rel_pos_obs", "vel_com_obs"]
