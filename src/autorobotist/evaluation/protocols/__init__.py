"""Fitness protocols (registered by name in PROTOCOLS): ``debug``, ``open-loop``, ``paper``, ``ppo-short``.

Importing this package registers the built-in protocols; ``ppo`` imports torch and
stable-baselines3 only when a PPO evaluation runs.
"""

from autorobotist.evaluation.protocols import debug, open_loop, ppo  # noqa: F401
from autorobotist.evaluation.protocols.base import PROTOCOLS, FitnessProtocol, Outcome, make_protocol

__all__ = ["PROTOCOLS", "FitnessProtocol", "Outcome", "make_protocol"]
