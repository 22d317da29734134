"""``paper`` and ``ppo-short``: fitness = best deterministic evaluation return of a PPO controller.

``paper`` is the protocol of the paper's Appendix B (and EvoGym 1.0): stable-baselines3 PPO,
4 envs × 128 steps per update (512 steps), 4 epochs over minibatches of 128 (4 minibatches),
learning rate 2.5e-4 decayed linearly to 0 over the run, clip range 0.1, γ 0.99, GAE λ 0.95,
entropy coefficient 0.01, value-loss coefficient 0.5, max gradient norm 0.5, an MLP policy, 512,000
env steps (1,000 updates).  Every ``eval_interval`` = 50 updates, and once more at the end, the
current policy runs one deterministic episode (the Gaussian's mean action) of the task's full length
on a separate env; the fitness is the best such return seen during training.  ``paper`` accepts no
parameter changes (only its own values, so a stored parameter record round-trips).

``ppo-short`` is the same recipe with every field configurable and a default budget of 102,400 steps
(200 updates), for cheap screening and tests.

Choices the paper does not fix, documented here:

- Policy: sb3's default ``MlpPolicy`` for PPO: separate policy and value MLPs with two hidden layers
  of 64 tanh units, orthogonal initialisation, state-independent log std initialised at 0.
  Actions are sampled from the Gaussian and clipped to the env's bounds [0.6, 1.6] by sb3.
- Observation normalisation: off (the paper does not list it; EvoGym 1.0's own PPO code normalised
  observations).  ``normalize_observations=True`` wraps the training envs in ``VecNormalize``
  (observations only, no reward normalisation) and evaluates with the frozen running statistics.
- A budget that is not a multiple of ``n_envs × n_steps`` is rounded up to whole updates (the
  recorded ``env_steps`` is the real count).  The learning rate at update ``u`` (0-based) of ``U`` is
  ``lr · (1 - u / U)``, as in CleanRL and sb3.
- The environments run in-process (``DummyVecEnv``) and torch uses one thread, so one evaluation
  uses one core; parallelism comes from the evaluation engine's workers.

Determinism: ``PPO(seed=seed)`` seeds Python's ``random``, NumPy's global generator and torch (note:
these are process-global side effects) and the training envs (env ``i`` gets ``seed + i``); the
evaluation env is reset with ``seed + 1000``.  EvoGym is deterministic and torch on CPU with one
thread gives bit-identical results on the same machine and library versions, so a repeated
evaluation reproduces the fitness exactly.  Different CPUs (SIMD code paths) or torch / sb3
versions may give different floating-point results; ``versions`` records them.

Details recorded: ``env_steps`` (training), ``eval_env_steps``, ``n_updates``, ``eval_curve``
(list of ``[update, return]``), ``best_update``, wall time split into simulation (``sim_s``, the
training envs' ``step``/``reset``), evaluation episodes (``eval_s``) and the learner (``learner_s``:
everything else: policy inference during rollouts, GAE, SGD), the same in process CPU seconds
(``cpu_s``, ``sim_cpu_s``, ``eval_cpu_s``: unlike wall time, not inflated when other processes
compete for the core), params, seed and library versions.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from autorobotist.design.body import Body
from autorobotist.evaluation.protocols.base import FitnessProtocol, Outcome, register


# ---------------------------------------------------------------------------------------------
# Config
# ---------------------------------------------------------------------------------------------
@dataclass
class PPOConfig:
    """PPO hyperparameters; the defaults are the paper's (Appendix B)."""

    total_timesteps: int = 512_000
    """Training env steps (summed over the parallel envs); rounded up to whole updates."""
    n_envs: int = 4
    """Parallel training envs (in-process ``DummyVecEnv``)."""
    n_steps: int = 128
    """Rollout steps per env per update; one update consumes ``n_envs × n_steps`` env steps."""
    batch_size: int = 128
    """Minibatch size for the SGD epochs (512 / 128 = 4 minibatches)."""
    n_epochs: int = 4
    """Passes over each rollout."""
    learning_rate: float = 2.5e-4
    """Initial Adam learning rate."""
    lr_schedule: str = "linear"
    """"linear": decayed linearly to 0 over the run; "constant": fixed."""
    clip_range: float = 0.1
    """PPO ratio clipping ε (constant)."""
    gamma: float = 0.99
    """Discount factor γ."""
    gae_lambda: float = 0.95
    """GAE λ."""
    ent_coef: float = 0.01
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value-loss coefficient."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layer widths of both the policy and the value MLP (sb3's PPO default: 64, 64, tanh)."""
    eval_interval: int = 50
    """Evaluate the deterministic policy every this many updates (and always after the last)."""
    normalize_observations: bool = False
    """Running mean/std observation normalisation (``VecNormalize``, observations only); not in the paper."""

    def __post_init__(self) -> None:
        self.net_arch = tuple(int(w) for w in self.net_arch)
        for name in ("total_timesteps", "n_envs", "n_steps", "batch_size", "n_epochs", "eval_interval"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"PPO: {name} must be >= 1, got {getattr(self, name)}")
        if self.lr_schedule not in ("linear", "constant"):
            raise ValueError(f"PPO: lr_schedule must be 'linear' or 'constant', got {self.lr_schedule!r}")
        if self.batch_size > self.n_envs * self.n_steps:
            raise ValueError(
                f"PPO: batch_size {self.batch_size} exceeds the rollout size n_envs × n_steps = "
                f"{self.n_envs * self.n_steps}"
            )
        if not self.net_arch or min(self.net_arch) < 1:
            raise ValueError(f"PPO: net_arch must be positive layer widths, got {list(self.net_arch)}")

    @property
    def steps_per_update(self) -> int:
        return self.n_envs * self.n_steps

    @property
    def n_updates(self) -> int:
        return math.ceil(self.total_timesteps / self.steps_per_update)


@dataclass
class ShortPPOConfig(PPOConfig):
    """The paper's PPO with a small default budget; every field may be changed."""

    total_timesteps: int = 102_400
    """Training env steps (summed over the parallel envs); rounded up to whole updates (default 200)."""


# ---------------------------------------------------------------------------------------------
# Helpers: wall-time accounting of the simulator and the evaluation episode
# ---------------------------------------------------------------------------------------------
class _Clock:
    """Accumulated wall (``seconds``) and process CPU (``cpu``) seconds inside env ``step`` / ``reset``."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.cpu = 0.0

    def add(self, wall0: float, cpu0: float) -> None:
        self.seconds += time.perf_counter() - wall0
        self.cpu += time.process_time() - cpu0


class _TimedEnv(gym.Wrapper):
    """Adds the time of every ``step`` / ``reset`` of the wrapped env to a shared :class:`_Clock`."""

    def __init__(self, env: gym.Env, clock: _Clock):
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


def _deterministic_episode(model: Any, env: gym.Env, seed: int, normalize: Any | None) -> tuple[float, int]:
    """One episode of ``env`` (its full length) with the policy's mean action; (return, steps)."""
    obs, _ = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        x = normalize.normalize_obs(obs) if normalize is not None else obs
        action, _ = model.predict(x, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        steps += 1
        if terminated or truncated:
            return total, steps


# ---------------------------------------------------------------------------------------------
# The protocols
# ---------------------------------------------------------------------------------------------
@register
class ShortPPOProtocol(FitnessProtocol):
    """``ppo-short``: the paper's PPO recipe with a configurable (default small) budget."""

    name = "ppo-short"
    Config = ShortPPOConfig

    @staticmethod
    def versions() -> dict[str, str]:
        import stable_baselines3
        import torch

        return {**FitnessProtocol.versions(), "torch": torch.__version__,
                "stable_baselines3": stable_baselines3.__version__}

    def evaluate(self, body: Body, task: str, size: int, seed: int) -> Outcome:
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        from autorobotist.tasks.registry import make_env

        cfg: PPOConfig = self.config
        n_updates = cfg.n_updates
        total_timesteps = n_updates * cfg.steps_per_update
        eval_seed = seed + 1000

        # ---- environments: n_envs training envs in-process, one separate evaluation env --------
        sim_clock, eval_clock = _Clock(), _Clock()
        vec_env: Any = DummyVecEnv(
            [lambda: _TimedEnv(make_env(task, size, body), sim_clock) for _ in range(cfg.n_envs)]
        )
        if cfg.normalize_observations:
            vec_env = VecNormalize(vec_env, norm_obs=True, norm_reward=False, gamma=cfg.gamma)
        eval_env = _TimedEnv(make_env(task, size, body), eval_clock)

        # ---- evaluation schedule: after every eval_interval updates and after the last one -------
        curve: list[list[float]] = []
        eval_steps = 0

        def evaluate_policy(update: int) -> None:
            nonlocal eval_steps
            normalize = vec_env if cfg.normalize_observations else None
            ret, steps = _deterministic_episode(model, eval_env, eval_seed, normalize)
            eval_steps += steps
            curve.append([update, ret])

        class EvalEvery(BaseCallback):
            """Counts finished updates (one per rollout) and runs the evaluation episodes."""

            def __init__(self) -> None:
                super().__init__()
                self.updates_done = -1

            def _on_rollout_start(self) -> None:  # called after each update, before the next rollout
                self.updates_done += 1
                if self.updates_done > 0 and self.updates_done % cfg.eval_interval == 0:
                    evaluate_policy(self.updates_done)

            def _on_step(self) -> bool:
                return True

            def _on_training_end(self) -> None:
                evaluate_policy(self.updates_done + 1)

        # ---- the learner --------------------------------------------------------------------------
        lr0 = cfg.learning_rate
        learning_rate: Any = lr0
        if cfg.lr_schedule == "linear":  # sb3 passes progress_remaining = 1 - num_timesteps / total
            learning_rate = lambda progress_remaining: lr0 * progress_remaining  # noqa: E731
        previous_threads = torch.get_num_threads()
        torch.set_num_threads(1)
        t_start, cpu_start = time.perf_counter(), time.process_time()
        try:
            model = PPO(
                "MlpPolicy",
                vec_env,
                learning_rate=learning_rate,
                n_steps=cfg.n_steps,
                batch_size=cfg.batch_size,
                n_epochs=cfg.n_epochs,
                gamma=cfg.gamma,
                gae_lambda=cfg.gae_lambda,
                clip_range=cfg.clip_range,
                ent_coef=cfg.ent_coef,
                vf_coef=cfg.vf_coef,
                max_grad_norm=cfg.max_grad_norm,
                policy_kwargs={"net_arch": {"pi": list(cfg.net_arch), "vf": list(cfg.net_arch)}},
                seed=seed,
                device="cpu",
                verbose=0,
            )
            model.learn(total_timesteps=total_timesteps, callback=EvalEvery(), progress_bar=False)
            env_steps = int(model.num_timesteps)
        finally:
            wall, cpu = time.perf_counter() - t_start, time.process_time() - cpu_start
            torch.set_num_threads(previous_threads)
            vec_env.close()
            eval_env.close()

        best_update, fitness = max(curve, key=lambda ur: ur[1])  # first of equal maxima
        details = self.record(seed)
        details.update(
            {
                "env_steps": env_steps,
                "eval_env_steps": eval_steps,
                "n_updates": n_updates,
                "eval_curve": curve,
                "best_update": int(best_update),
                "wall_s": round(wall, 3),
                "sim_s": round(sim_clock.seconds, 3),
                "eval_s": round(eval_clock.seconds, 3),
                "learner_s": round(wall - sim_clock.seconds - eval_clock.seconds, 3),
                "cpu_s": round(cpu, 3),
                "sim_cpu_s": round(sim_clock.cpu, 3),
                "eval_cpu_s": round(eval_clock.cpu, 3),
            }
        )
        return Outcome(float(fitness), env_steps, details)


@register
class PaperPPOProtocol(ShortPPOProtocol):
    """``paper``: the paper's PPO protocol (512k steps); its parameters cannot be changed."""

    name = "paper"
    Config = PPOConfig

    @classmethod
    def from_params(cls, params: dict[str, Any] | None = None) -> FitnessProtocol:
        proto = super().from_params(params)
        fixed = PPOConfig()
        changed = {
            f.name: getattr(proto.config, f.name)
            for f in dataclasses.fields(PPOConfig)
            if getattr(proto.config, f.name) != getattr(fixed, f.name)
        }
        if changed:
            raise ValueError(
                f"protocol 'paper' is fixed to the paper's values; cannot change {sorted(changed)} "
                f"(got {changed}); use 'ppo-short' for a different budget or hyperparameters"
            )
        return proto


__all__ = ["PPOConfig", "PaperPPOProtocol", "ShortPPOConfig", "ShortPPOProtocol"]
