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
class TaskSpec:
    """One task. ``episode_steps`` is the upstream episode length (also kept at 10×10)."""

    name: str
    family: str
    objective: str
    description: str
    episode_steps: int
    budget_5x5: int
    budget_10x10: int = 1000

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
        ),
        TaskSpec(
            "BridgeWalker-v0", "BridgeWalker", "bridge traversal",
            "Walk as far as possible to the right across a soft, sagging rope bridge.", 500, 250,
        ),
        TaskSpec(
            "Balancer-v0", "Balancer", "balance on a beam",
            "Stay upright and balanced on top of a thin pole without falling off.", 600, 500,
        ),
        TaskSpec(
            "Carrier-v0", "Carrier", "object carrying",
            "Carry a box placed on top of the robot as far as possible to the right without dropping it.",
            500, 500,
        ),
        TaskSpec(
            "Climber-v0", "Climber", "vertical traversal",
            "Climb as high as possible up a vertical channel between two walls.", 400, 500,
        ),
        TaskSpec(
            "Jumper-v0", "Jumper", "coordinated jumping",
            "Jump as high as possible in place on flat ground.", 500, 750,
        ),
        TaskSpec(
            "Pusher-v0", "Pusher", "object pushing",
            "Push a box lying on the ground as far as possible to the right, staying close to it.",
            500, 750,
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
