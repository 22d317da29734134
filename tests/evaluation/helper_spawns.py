"""Every PPO env helper process a test starts (``ppo_envs`` spawns them with ``subprocess.Popen``)."""

from __future__ import annotations

import subprocess


def count_spawns(monkeypatch) -> list[subprocess.Popen]:
    """The helper processes started from now on, in order (``Popen`` wrapped for the test's duration)."""
    from autorobotist.evaluation.protocols import ppo_envs

    started: list[subprocess.Popen] = []
    real_popen = subprocess.Popen

    def popen(*args, **kwargs):
        started.append(real_popen(*args, **kwargs))
        return started[-1]

    monkeypatch.setattr(ppo_envs.subprocess, "Popen", popen)
    return started
