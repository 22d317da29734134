"""Build a task's gymnasium environment for a body (5×5 upstream, 10×10 from :mod:`.large`).

Above both the registry and the 10×10 module, so neither imports the other back.
"""

from __future__ import annotations

import warnings

from autorobotist.design.body import Body
from autorobotist.design.validity import InvalidBodyError, check
from autorobotist.tasks.registry import get_task


def make_env(task: str, size: int, body: Body, render_mode: str | None = None, **kwargs):
    """Build the gymnasium environment for a feasible ``size``×``size`` body.

    Invalid bodies never reach the simulator: :class:`InvalidBodyError` names the violations.
    """
    import gymnasium as gym

    import autorobotist.tasks.large  # noqa: F401  (registers the 10x10 variants with gymnasium)

    spec = get_task(task)
    violations = check(body, size)
    if violations:
        raise InvalidBodyError(violations)
    with warnings.catch_warnings():
        # gymnasium calls Pusher-v0, Balancer-v0, Climber-v0, Carrier-v0 "out of date" because other
        # packages register the same names at v5; EvoGym's v0 is the right version here.
        warnings.filterwarnings("ignore", message=".*is out of date")
        return gym.make(
            spec.env_id(size),
            body=body.grid.astype(float),
            connections=body.connections(),
            render_mode=render_mode,
            **kwargs,
        )
