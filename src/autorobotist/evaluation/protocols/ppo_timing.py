"""Timing of a PPO evaluation: where its wall and CPU seconds go (simulator, evaluation episodes).

Shared by the fast loop (:mod:`.ppo`) and the reference loop (:mod:`.ppo_reference`); nothing here touches
the arithmetic of training.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym


class Clock:
    """Accumulated wall (``seconds``) and process CPU (``cpu``) seconds inside env ``step`` / ``reset``."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.cpu = 0.0

    def add(self, wall0: float, cpu0: float) -> None:
        self.seconds += time.perf_counter() - wall0
        self.cpu += time.process_time() - cpu0

    def add_busy(self, wall0: float) -> None:
        """Add a span that never waits (its CPU is its wall) without reading the process CPU clock, a
        system call: the several-core rollout's send of each step's actions."""
        elapsed = time.perf_counter() - wall0
        self.seconds += elapsed
        self.cpu += elapsed


class TimedEnv(gym.Wrapper):
    """Adds the time of every ``step`` / ``reset`` of the wrapped env to a shared :class:`Clock`."""

    def __init__(self, env: gym.Env, clock: Clock):
        super().__init__(env)
        self.clock = clock

    def step(self, action: Any) -> Any:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        out = self.env.step(action)
        self.clock.add(wall0, cpu0)
        return out

    def reset(self, **kwargs: Any) -> Any:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        out = self.env.reset(**kwargs)
        self.clock.add(wall0, cpu0)
        return out
