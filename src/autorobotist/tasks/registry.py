"""The task registry: seven EvoGym tasks, each at 5×5 (upstream ids) and 10×10 (our ids).

``TASKS`` maps the canonical name (``"Walker-v0"``) to a :class:`TaskSpec`.  The 10×10 variants are
registered with gymnasium as ``"<name>-10x10"`` by :mod:`autorobotist.tasks.large`;
:func:`autorobotist.tasks.envs.make_env` builds an environment of either size.
"""

from __future__ import annotations

from dataclasses import dataclass

SIZES = (5, 10)


class UnknownTaskError(KeyError):
    """The task name or size is not in the registry."""

    def __str__(self) -> str:  # KeyError quotes its message; show it plainly
        return str(self.args[0])


@dataclass(frozen=True)
class StepSpec:
    """How a task's env builds its observation and reward from shared pieces, as its upstream ``step``
    does (read by :mod:`autorobotist.tasks.fused`, which reproduces that ``step`` bit for bit).

    Pieces of the observation, in order (``obs``): ``"vel_com"`` the robot's centre-of-mass velocity
    ``(2,)``; ``"ort"`` its orientation ``(1,)``; ``"rel_pos"`` its point positions relative to their
    centre ``(2n,)``; ``"floor"`` the terrain distances below it (``sight`` voxels each side,
    ``(2·sight+1,)``); ``"package"`` robot velocity, package-to-robot offset and package velocity
    ``(6,)`` (EvoGym's ``PackageBase.get_obs``).  Rewards (``reward``): ``"dx"`` / ``"dy"`` the robot
    centre's displacement; ``"jump"`` ``10·dy − 5·|dx|``; ``"env"`` the env's own ``get_reward`` of
    robot positions (Balancer), ``"carry"`` / ``"push"`` the env's package rewards (``get_reward_carry``
    / ``get_reward``), which carry the task's parameters (thresholds, targets).
    """

    upstream_step: str
    """Qualified name of the upstream ``step`` this describes (``"WalkingFlat.step"``); an env whose
    class resolves ``step`` to anything else is stepped through its own ``step`` instead."""
    obs: tuple[str, ...]
    """Observation pieces in concatenation order."""
    reward: str
    """Reward piece (see the class docstring)."""
    goal: tuple[int, float] | None = None
    """``(axis, voxels)``: the episode ends with +1 when the robot centre passes ``voxels`` on ``axis``."""
    package: bool = False
    """Whether the package object is read (positions and velocities)."""
    sight: int = 0
    """Voxels each side of the ``"floor"`` piece."""


@dataclass(frozen=True)
class TaskSpec:
    """One task. ``episode_steps`` is the upstream episode length (also kept at 10×10)."""

    name: str
    family: str
    objective: str
    description: str
    episode_steps: int
    budget_5x5: int
    budget_10x10: int = 1000
    step: StepSpec | None = None
    """The upstream step as pieces (:mod:`autorobotist.tasks.fused`); ``None``: use the env's own step."""

    def env_id(self, size: int) -> str:
        if size not in SIZES:
            raise UnknownTaskError(f"size {size} is not supported for {self.name}; sizes: {list(SIZES)}")
        return self.name if size == 5 else f"{self.name}-{size}x{size}"

    def budget(self, size: int) -> int:
        return self.budget_5x5 if size == 5 else self.budget_10x10


TASKS: dict[str, TaskSpec] = {
    t.name: t
    for t in [
        TaskSpec(
            "Walker-v0", "Walker", "flat-ground locomotion",
            "Walk as far as possible to the right on flat ground within the episode.", 500, 250,
            step=StepSpec("WalkingFlat.step", ("vel_com", "rel_pos"), "dx", goal=(0, 99.0)),
        ),
        TaskSpec(
            "BridgeWalker-v0", "BridgeWalker", "bridge traversal",
            "Walk as far as possible to the right across a soft, sagging rope bridge.", 500, 250,
            step=StepSpec("SoftBridge.step", ("vel_com", "ort", "rel_pos"), "dx", goal=(0, 60.0)),
        ),
        TaskSpec(
            "Balancer-v0", "Balancer", "balance on a beam",
            "Stay upright and balanced on top of a thin pole without falling off.", 600, 500,
            step=StepSpec("Balance.step", ("ort", "rel_pos"), "env"),
        ),
        TaskSpec(
            "Carrier-v0", "Carrier", "object carrying",
            "Carry a box placed on top of the robot as far as possible to the right without dropping it.",
            500, 500,
            step=StepSpec("CarrySmallRect.step", ("package", "rel_pos"), "carry", goal=(0, 99.0), package=True),
        ),
        TaskSpec(
            "Climber-v0", "Climber", "vertical traversal",
            "Climb as high as possible up a vertical channel between two walls.", 400, 500,
            step=StepSpec("Climb0.step", ("vel_com", "rel_pos"), "dy", goal=(1, 86.0)),
        ),
        TaskSpec(
            "Jumper-v0", "Jumper", "coordinated jumping",
            "Jump as high as possible in place on flat ground.", 500, 750,
            step=StepSpec("StationaryJump.step", ("vel_com", "rel_pos", "floor"), "jump", sight=2),
        ),
        TaskSpec(
            "Pusher-v0", "Pusher", "object pushing",
            "Push a box lying on the ground as far as possible to the right, staying close to it.",
            500, 750,
            step=StepSpec("PushSmallRect.step", ("package", "rel_pos"), "push", goal=(0, 99.0), package=True),
        ),
    ]
}

_ALIASES = {t.family.lower(): t.name for t in TASKS.values()}
_ALIASES |= {t.name.lower(): t.name for t in TASKS.values()}


def get_task(name: str) -> TaskSpec:
    """Look a task up by canonical name, family name, or a ``-10x10`` id (case-insensitive)."""
    key = name.strip().lower()
    for s in SIZES:
        key = key.removesuffix(f"-{s}x{s}")
    if key not in _ALIASES:
        raise UnknownTaskError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}")
    return TASKS[_ALIASES[key]]


def parse_task_id(env_id: str) -> tuple[TaskSpec, int]:
    """``"Carrier-v0-10x10"`` → (Carrier spec, 10); a bare name means 5×5."""
    spec = get_task(env_id)
    for s in SIZES:
        if env_id.strip().lower().endswith(f"-{s}x{s}"):
            return spec, s
    return spec, 5
