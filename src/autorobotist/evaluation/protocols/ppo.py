"""``paper`` and ``ppo-short``: fitness = best deterministic evaluation return of a PPO controller.

``paper`` trains a body the way EvoGym 1.0 did (the paper's PPO "follows EvoGym" and lists EvoGym
1.0's numbers in Appendix B), on EvoGym 2.0 environments.  EvoGym 1.0 (E1) trained with ikostrikov's
``pytorch-a2c-ppo-acktr-gail`` at commit 41332b7 (IK); this module is that recipe written out top to
bottom (CleanRL style) in torch, so every row of the comparison below is ours to match:

==========================  ==================================================================
E1 / IK detail              here
==========================  ==================================================================
+1 action offset            :class:`ActionOffset`: the policy acts in [-0.4, 0.6]; the simulator
                            gets ``clip(a + 1, 0.6, 1.6)``.  Used for training, every evaluation
                            episode and every rollout of a saved policy (:class:`PolicyController`).
observation normalisation   :class:`Normalizer`, sb3 ``VecNormalize`` semantics (running mean/var,
                            count init 1e-4, ε 1e-8, clip 10); evaluation on frozen statistics.
reward normalisation        on in training (discounted return variance at γ, clip 10, the return
                            reset at episode ends); evaluation returns are raw.
value loss                  clipped at ±``clip_range`` (0.1) around the rollout's value prediction;
                            loss ``vf_coef · 0.5 · max(...)`` = 0.25 × squared error (IK ppo.py).
advantage normalisation     once over the whole rollout (512 samples), ``std + 1e-5``.
time-outs                   terminal (no bootstrap of V(s_T)), ``use_proper_time_limits=False``.
policy                      separate actor and critic MLPs 64-64 tanh, orthogonal init gain √2,
                            zero biases; value head gain √2; action-mean head gain 1
                            (``action_head_gain``); state-independent log σ initialised to 0.
rollout / update            4 envs × 128 steps; 4 epochs × 4 minibatches of 128 drawn by a random
                            permutation; clip 0.1; γ 0.99; GAE λ 0.95; entropy 0.01; grad-norm
                            0.5; Adam ε 1e-5.
learning rate               ``lr_schedule``: ``"evogym1"`` (default) is what E1's code ran:
                            ``--use-linear-lr-decay`` over its default horizon of 10M env steps
                            (19,531 updates), so over 1000 updates the rate falls only 2.5e-4 →
                            2.37e-4; ``"linear-to-zero"`` is the paper table's "decay to 0" over
                            this run's updates; ``"constant"``.  Default reason: the paper's
                            numbers came from E1's code, and the schedule then does not depend on
                            the budget, so a shorter run is an exact prefix of a longer one.
termination / evaluation    updates ``j = 0 … U`` with ``U = total_timesteps / 512`` (E1's
                            ``TerminationCondition(1000)`` stops after update 1000: 1001 updates,
                            512,512 env steps); after update ``j`` with ``j % 50 == 0`` and more
                            than one finished training episode, one deterministic episode (the
                            Gaussian's mean) on a fresh env; fitness = the best such raw return
                            (E1's ``max_determ_avg_reward``: 20 evaluations, j = 50 … 1000).
==========================  ==================================================================

Deviations, stated: (1) if a budget is so small that no evaluation happened by the last update, the
last update is evaluated anyway (never at the paper's budget, where j = 1000 is evaluated); (2) action
sampling, initialisation and minibatch order draw from one explicit ``torch.Generator`` seeded with
``seed``, not torch's global RNG, so the numbers are reproducible but not IK's bit for bit (the
environments are EvoGym 2.0's anyway); (3) E1's Monitor rounded episode returns to 6 decimals; we
keep full precision.

``ppo-short`` is the same recipe with every field configurable and a default budget of 102,400
steps (U = 200).  With the default schedule a ``ppo-short`` run is bit for bit the first U updates of
a ``paper`` run of the same body and seed, so its fitness equals the ``paper`` curve's best up to
update U.  ``paper`` accepts no parameter changes.

The recipe has a version (:attr:`ShortPPOProtocol.version`), part of every parameter record and so
of every cache key: results of the earlier recipe (sb3 defaults, no offset, no normalisation: version
1) are never served as this one, and a run started under it cannot be resumed under this one.

Determinism: one torch thread, an explicit generator; EvoGym is deterministic, so a repeated
evaluation reproduces the fitness bit for bit on the same machine and library versions
(``versions`` records them).

Details recorded: ``env_steps`` (training), ``eval_env_steps``, ``n_updates``, ``eval_curve``
(list of ``[update j, return]``), ``best_update``, wall time split into simulation (``sim_s``: the
training envs' ``step``/``reset``), evaluation episodes (``eval_s``) and the learner (``learner_s``:
everything else), the same in process CPU seconds (``cpu_s``, ``sim_cpu_s``, ``eval_cpu_s``).
The policy that earned the fitness (the actor's weights and the observation statistics at the best
evaluation) comes back as the artifact ``"policy"`` (:func:`policy_bytes`), which runs may keep.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import gymnasium as gym
import numpy as np

from autorobotist.design.body import Body
from autorobotist.evaluation.protocols.base import FitnessProtocol, Outcome
from autorobotist.evaluation.protocols.ppo_critic import (
    CRITIC_PARAMS,
    LearnerHalf,
    clip_coefficient,
    clipped_value_loss,
    combined_coefficient,
    split_names,
)
from autorobotist.evaluation.protocols.ppo_normalize import Normalizer, RunningMeanStd, mean_var, native_kernels
from autorobotist.evaluation.protocols.ppo_optim import FlatAdam
from autorobotist.evaluation.protocols.ppo_policy import (
    PolicyController,
    clip_floats,
    normalize_obs,
    policy_bytes,
    run_episode,
)
from autorobotist.evaluation.protocols.ppo_timing import Clock, TimedEnv

if TYPE_CHECKING:
    from autorobotist.evaluation.protocols.ppo_envs import RemoteCritic, TrainingEnvs

LR_SCHEDULES = ("evogym1", "linear-to-zero", "constant")
EVOGYM1_LR_HORIZON_STEPS = 10_000_000
"""E1's ``--num-env-steps`` default: the horizon of its linear learning-rate decay."""


# ---------------------------------------------------------------------------------------------
# Config
# ---------------------------------------------------------------------------------------------
MAX_TIMESTEPS = 10**9
"""Largest ``total_timesteps`` (about 2,000x the paper's 512,512)."""
MAX_COUNT = 1_000_000
"""Largest value of the other PPO counts (envs, steps per rollout, epochs, layer widths...)."""


@dataclass
class PPOConfig:
    """PPO hyperparameters; the defaults are the paper's Appendix B / EvoGym 1.0's."""

    total_timesteps: int = 512_000
    """Training budget in env steps (summed over the envs); ``U = ceil(total / (n_envs·n_steps))`` is the
    index of the last update, so ``U + 1`` updates run (E1: ``TerminationCondition(1000)``)."""
    n_envs: int = 4
    """Parallel training envs, stepped in-process one after the other."""
    n_steps: int = 128
    """Rollout steps per env per update; one update consumes ``n_envs × n_steps`` env steps."""
    batch_size: int = 128
    """Minibatch size (E1: 512 samples / ``num_mini_batch`` 4); must divide the rollout size."""
    n_epochs: int = 4
    """Passes over each rollout."""
    learning_rate: float = 2.5e-4
    """Initial Adam learning rate."""
    lr_schedule: str = "evogym1"
    """``"evogym1"``: linear decay over 10M env steps (E1's code; ≈ constant here); ``"linear-to-zero"``:
    to 0 over this run (the paper's table); ``"constant"``."""
    adam_eps: float = 1e-5
    """Adam ε."""
    clip_range: float = 0.1
    """PPO ratio clipping ε, also the value-clipping range."""
    clip_value_loss: bool = True
    """Clip the value prediction to ±``clip_range`` around the rollout's (IK ``use_clipped_value_loss``)."""
    gamma: float = 0.99
    """Discount factor γ (also of the reward normaliser's running return)."""
    gae_lambda: float = 0.95
    """GAE λ."""
    ent_coef: float = 0.01
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value-loss coefficient, applied to IK's ``0.5 · squared error`` (effective weight 0.25)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layer widths of both the actor and the critic MLP (tanh)."""
    action_head_gain: float = 1.0
    """Orthogonal-init gain of the action-mean layer (IK: 1)."""
    action_offset: float = 1.0
    """Added to the policy's action before the simulator clips it to [0.6, 1.6] (E1: +1)."""
    normalize_observations: bool = True
    """Running mean/std observation normalisation in training, frozen for evaluation (E1: on)."""
    normalize_rewards: bool = True
    """Divide training rewards by the running std of the discounted return (E1: on)."""
    clip_obs: float = 10.0
    """Clip of normalised observations."""
    clip_reward: float = 10.0
    """Clip of normalised rewards."""
    eval_interval: int = 50
    """Evaluate the deterministic policy after every update ``j`` with ``j % eval_interval == 0``."""

    def __post_init__(self) -> None:
        self.net_arch = tuple(int(w) for w in self.net_arch)
        for name in ("total_timesteps", "n_envs", "n_steps", "batch_size", "n_epochs", "eval_interval"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"PPO: {name} must be an integer >= 1, got {value!r}")
            top = MAX_TIMESTEPS if name == "total_timesteps" else MAX_COUNT
            if value > top:  # 10**23 would run until killed
                raise ValueError(f"PPO: {name} must be at most {top:,}, got {value:.3g}")
        if any(w > MAX_COUNT for w in self.net_arch):
            raise ValueError(f"PPO: net_arch layer widths must be at most {MAX_COUNT:,}")
        for name in ("learning_rate", "adam_eps", "clip_range", "max_grad_norm", "clip_obs", "clip_reward"):
            _check_real(name, getattr(self, name), low=0.0, low_open=True)
        for name in ("ent_coef", "vf_coef", "action_head_gain"):
            _check_real(name, getattr(self, name), low=0.0)
        for name in ("gamma", "gae_lambda"):
            _check_real(name, getattr(self, name), low=0.0, high=1.0)
        _check_real("action_offset", self.action_offset)
        for name in ("clip_value_loss", "normalize_observations", "normalize_rewards"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"PPO: {name} must be true or false, got {getattr(self, name)!r}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"PPO: lr_schedule must be one of {list(LR_SCHEDULES)}, got {self.lr_schedule!r}")
        if self.steps_per_update % self.batch_size:
            raise ValueError(
                f"PPO: batch_size {self.batch_size} must divide the rollout size n_envs × n_steps = "
                f"{self.steps_per_update}"
            )
        if not self.net_arch or min(self.net_arch) < 1:
            raise ValueError(f"PPO: net_arch must be positive layer widths, got {list(self.net_arch)}")

    @property
    def steps_per_update(self) -> int:
        return self.n_envs * self.n_steps

    @property
    def last_update(self) -> int:
        """``U``: training stops after update ``j = U`` (0-based), so ``U + 1`` updates run."""
        return math.ceil(self.total_timesteps / self.steps_per_update)

    @property
    def n_updates(self) -> int:
        return self.last_update + 1

    def learning_rate_at(self, j: int) -> float:
        """The learning rate of update ``j`` (E1 ``update_linear_schedule``: set before the rollout)."""
        if self.lr_schedule == "constant":
            return self.learning_rate
        horizon = (EVOGYM1_LR_HORIZON_STEPS // self.n_steps // self.n_envs if self.lr_schedule == "evogym1"
                   else self.n_updates)
        return self.learning_rate - self.learning_rate * (j / float(horizon))


def _check_real(name: str, value: Any, low: float | None = None, high: float | None = None,
                low_open: bool = False) -> None:
    """A finite real number within the given bounds, or a ValueError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"PPO: {name} must be a finite number, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise ValueError(f"PPO: {name} must be {'>' if low_open else '>='} {low}, got {value!r}")
    if high is not None and value > high:
        raise ValueError(f"PPO: {name} must be <= {high}, got {value!r}")


@dataclass
class ShortPPOConfig(PPOConfig):
    """The paper's PPO with a small default budget; every field may be changed."""

    total_timesteps: int = 102_400
    """Training budget in env steps; the last update index is ``total / 512`` (default 200: 201 updates)."""


# ---------------------------------------------------------------------------------------------
# Environment side: the action offset, timing, normalisation
# ---------------------------------------------------------------------------------------------
class ActionOffset(gym.ActionWrapper):
    """E1's action meaning: the policy's action ``a`` (shape ``(n_actuators,)``) becomes ``clip(a + offset,
    0.6, 1.6)``; the wrapped action space is the simulator's shifted by ``-offset``."""

    def __init__(self, env: gym.Env, offset: float = 1.0):
        super().__init__(env)
        self.offset = float(offset)
        inner = env.action_space
        self.low, self.high = inner.low.copy(), inner.high.copy()
        self.action_space = gym.spaces.Box(self.low - self.offset, self.high - self.offset, dtype=inner.dtype)

    def action(self, action: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(action, dtype=np.float64) + self.offset, self.low, self.high)


# ---------------------------------------------------------------------------------------------
# The actor-critic (IK's MLPBase + DiagGaussian)
# ---------------------------------------------------------------------------------------------
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def _build_actor_critic(obs_dim: int, act_dim: int, cfg: PPOConfig, gen: Any) -> Any:
    """Separate tanh MLPs, orthogonal init from ``gen``: modules ``actor``, ``critic``, ``value_head``,
    ``mean_head`` and the parameter ``log_std`` (shape ``(act_dim,)``, 0)."""
    import torch
    from torch import nn

    def mlp() -> nn.Sequential:
        layers: list[nn.Module] = []
        width = obs_dim
        for hidden in cfg.net_arch:
            layers += [nn.Linear(width, hidden), nn.Tanh()]
            width = hidden
        return nn.Sequential(*layers)

    net = nn.Module()
    net.actor = mlp()
    net.critic = mlp()
    net.value_head = nn.Linear(cfg.net_arch[-1], 1)
    net.mean_head = nn.Linear(cfg.net_arch[-1], act_dim)
    net.log_std = nn.Parameter(torch.zeros(act_dim))
    with torch.no_grad():
        for module, gain in ((net.actor, math.sqrt(2)), (net.critic, math.sqrt(2)),
                             (net.value_head, math.sqrt(2)), (net.mean_head, cfg.action_head_gain)):
            for layer in module.modules():
                if isinstance(layer, nn.Linear):
                    nn.init.orthogonal_(layer.weight, gain=gain, generator=gen)
                    nn.init.zeros_(layer.bias)
    return net


def _rollout_log_prob(actions: Any, mean: Any, two_var: Any, log_std: Any) -> Any:
    """The rollout's Gaussian log-density with its per-rollout constants hoisted (``two_var`` = 2σ²):
    ``actions`` and ``mean`` ``(..., act_dim)`` → ``(...)``."""
    return (-((actions - mean) ** 2) / two_var - log_std - _LOG_SQRT_2PI).sum(-1)


@functools.cache
def rollout_log_prob_batches(n_steps: int, n_envs: int, act_dim: int) -> bool:
    """Whether :func:`_rollout_log_prob` over a whole rollout ``(n_steps, n_envs, act_dim)`` gives, on this
    machine, the bits of one call per step ``(n_envs, act_dim)``: elementwise IEEE operations then a sum
    over each row, whose order could depend on the kernel torch picks for the batch's shape.  Checked on
    random values (tiny, large and negative entries) before a run relies on it."""
    import torch

    gen = torch.Generator().manual_seed(act_dim)
    log_std = torch.randn(act_dim, generator=gen) * 0.5
    two_var = 2.0 * (2.0 * log_std).exp()
    mean = torch.randn(n_steps, n_envs, act_dim, generator=gen) * torch.tensor([1e-6, 1.0, 1e3]).repeat(
        act_dim // 3 + 1)[:act_dim]
    actions = mean + log_std.exp() * torch.randn(n_steps, n_envs, act_dim, generator=gen)
    with torch.inference_mode():
        each = torch.stack([_rollout_log_prob(actions[t], mean[t], two_var, log_std) for t in range(n_steps)])
        whole = _rollout_log_prob(actions, mean, two_var, log_std)
    return each.numpy().tobytes() == whole.numpy().tobytes()


def _mlp_value(x: Any, layers: list[tuple[Any, Any]], head_w: Any, head_b: Any) -> Any:
    """The critic: tanh layers ``layers`` then a linear head, rows ``x`` ``(m, obs_dim)`` → ``(m,)``."""
    from torch.nn.functional import linear

    h = x
    for w, b in layers:
        h = linear(h, w, b).tanh()
    return linear(h, head_w, head_b).squeeze(-1)


def rollout_values(obs: Any, steps_per_call: int, layers: list[tuple[Any, Any]], head_w: Any,
                   head_b: Any) -> Any:
    """V of a rollout's observations ``obs`` ``(n_steps + 1, n_envs, obs_dim)`` → ``(n_steps + 1, n_envs)``,
    in calls of ``steps_per_call`` steps' rows (the last call takes what is left)."""
    import torch

    n, n_envs, obs_dim = obs.shape
    return torch.cat([_mlp_value(obs[s:s + steps_per_call].reshape(-1, obs_dim), layers, head_w, head_b)
                      for s in range(0, n, steps_per_call)]).reshape(n, n_envs)


def random_critic(obs_dim: int, hidden: tuple[int, ...], gen: Any) -> tuple[list[tuple[Any, Any]], Any, Any]:
    """A critic of random weights from ``gen`` for :func:`rollout_values`: tanh layers ``obs_dim → hidden``
    (weights ``(out, in)`` scaled by 1/√in, biases ``(out,)``), and a head ``(1, hidden[-1])``, ``(1,)``."""
    import torch

    widths = [obs_dim, *hidden]
    layers = [(torch.randn(o, i, generator=gen) / math.sqrt(i), torch.randn(o, generator=gen) * 0.1)
              for i, o in itertools.pairwise(widths)]
    return layers, torch.randn(1, widths[-1], generator=gen), torch.randn(1, generator=gen)


@functools.cache
def rollout_value_steps(n_steps: int, n_envs: int, obs_dim: int, hidden: tuple[int, ...]) -> int:
    """How many steps' rows one critic call may take, on this machine, and give every row the bits of one
    call per step ``(n_envs, obs_dim)``: the most of ``n_steps + 1`` (the whole rollout), 64, 32, 16, 8, 4
    and 2 that does, else 1.  A GEMM's rounding depends on the kernel the BLAS picks for the shapes (and
    the rows' alignment, which a buffer of the rollout's own shape reproduces), not on the values; it is
    checked on random weights and observations of the run's shapes before a run relies on it."""
    import torch

    gen = torch.Generator().manual_seed(obs_dim)
    layers, head_w, head_b = random_critic(obs_dim, hidden, gen)
    obs = torch.randn(n_steps + 1, n_envs, obs_dim, generator=gen) * 3.0
    with torch.inference_mode():
        each = rollout_values(obs, 1, layers, head_w, head_b).numpy().tobytes()
        for k in sorted({n_steps + 1, 64, 32, 16, 8, 4, 2}, reverse=True):
            if 1 < k <= n_steps + 1 and rollout_values(obs, k, layers, head_w, head_b).numpy().tobytes() == each:
                return k
    return 1


def _log_prob(mean: Any, log_std: Any, actions: Any) -> Any:
    """Diagonal Gaussian log-density summed over the action dimension: ``(batch,)``."""
    return (-((actions - mean) ** 2) / (2.0 * (2.0 * log_std).exp()) - log_std - _LOG_SQRT_2PI).sum(-1)


# ---------------------------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------------------------
@dataclass
class TrainResult:
    """What :func:`train` measured."""

    curve: list[list[float]]
    """``[[update j, deterministic return], ...]`` in order."""
    env_steps: int
    eval_env_steps: int
    policy: bytes
    """The policy at the best evaluation (:func:`policy_bytes`)."""
    helper_cpu_s: float = 0.0
    """Process CPU seconds of the env helper processes (``cores > 1``), not in this process's clock."""


SPLIT_LEARNER_MIN_UPDATES = 256
"""On several cores, the critic half of the update moves into an env helper for runs of at least this many
updates: the helper then imports torch (about 1.5 s of wall at the start) and each 5×5 update gains about
6 ms (``bench/RESULTS.md``, "Cores per evaluation"), so shorter runs keep the learner whole."""


@dataclass
class Layers:
    """The actor-critic's tensors as the loop uses them (the module's parameters themselves): hidden layers
    as ``(weight (out, in), bias (out,))`` pairs, the action-mean head ``(act_dim, width)``, ``(act_dim,)``,
    ``log_std`` ``(act_dim,)`` and the value head ``(1, width)``, ``(1,)``."""

    actor: list[tuple[Any, Any]]
    mean_w: Any
    mean_b: Any
    log_std: Any
    critic: list[tuple[Any, Any]]
    value_w: Any
    value_b: Any

    @classmethod
    def of(cls, module: Any) -> Layers:
        """The tensors of :func:`_build_actor_critic`'s ``module``."""
        from torch import nn

        def linear(seq: Any) -> list[tuple[Any, Any]]:
            return [(m.weight, m.bias) for m in seq if isinstance(m, nn.Linear)]

        return cls(linear(module.actor), module.mean_head.weight, module.mean_head.bias, module.log_std,
                   linear(module.critic), module.value_head.weight, module.value_head.bias)


class RolloutBuffers:
    """One run's rollout storage, allocated once, IK layout: index ``t`` of ``obs``, ``val`` and ``mask`` is
    the state before step ``t``.  Tensors ``obs`` ``(n_steps + 1, n_envs, obs_dim)`` (normalised), ``act``
    ``(n_steps, n_envs, act_dim)``, ``logp``, ``rew`` (normalised) and ``returns`` (GAE) ``(n_steps, n_envs)``,
    ``val`` and ``mask`` ``(n_steps + 1, n_envs)`` (0 where an episode ended at step ``t - 1``), each with a
    numpy view (``*_np``, the same memory: a float64 → float32 assignment is ``astype`` + copy) and
    ``obs_rows`` / ``act_rows``, step ``t``'s rows (views).  ``mean`` ``(n_steps, n_envs, act_dim)``: the
    action means, where :func:`rollout_log_prob_batches` lets the log-densities be computed after the
    rollout (else None).  The rollout actor's scratch: ``hidden_out``, one ``(n_envs, width)`` per hidden
    layer, ``mean_out`` and ``noise`` ``(n_envs, act_dim)`` (fresh tensors' alignment, as a per-step
    allocation would have)."""

    def __init__(self, n_steps: int, n_envs: int, obs_dim: int, act_dim: int, widths: tuple[int, ...]) -> None:
        import torch

        self.n_steps, self.n_envs, self.obs_dim, self.act_dim = n_steps, n_envs, obs_dim, act_dim
        self.obs = torch.zeros(n_steps + 1, n_envs, obs_dim)
        self.act = torch.zeros(n_steps, n_envs, act_dim)
        self.logp = torch.zeros(n_steps, n_envs)
        self.val = torch.zeros(n_steps + 1, n_envs)
        self.rew = torch.zeros(n_steps, n_envs)
        self.mask = torch.ones(n_steps + 1, n_envs)
        self.obs_np, self.val_np, self.rew_np = self.obs.numpy(), self.val.numpy(), self.rew.numpy()
        self.mask_np, self.act_np, self.logp_np = self.mask.numpy(), self.act.numpy(), self.logp.numpy()
        self.obs_rows, self.act_rows = self.obs.unbind(0), self.act.unbind(0)
        batched = rollout_log_prob_batches(n_steps, n_envs, act_dim)
        self.mean = torch.zeros(n_steps, n_envs, act_dim) if batched else None
        self.mean_np = None if self.mean is None else self.mean.numpy()
        self.hidden_out = [torch.empty(n_envs, w) for w in widths]
        self.mean_out, self.noise = torch.empty(n_envs, act_dim), torch.empty(n_envs, act_dim)
        self.mean_out_np = self.mean_out.numpy()
        self.returns_np = np.zeros((n_steps, n_envs), np.float32)
        self.returns = torch.from_numpy(self.returns_np)

    def carry_over(self) -> None:
        """The next rollout starts from this one's last state: row ``n_steps`` of ``obs`` and ``mask`` into row 0."""
        self.obs[0] = self.obs[self.n_steps]
        self.mask[0] = self.mask[self.n_steps]


def collect_rollout(envs: TrainingEnvs, norm: Normalizer, net: Layers, buf: RolloutBuffers, gen: Any,
                    sim_clock: Clock) -> int:
    """Rollout phase: ``n_steps`` on each env (:class:`~.ppo_envs.TrainingEnvs`, ended episodes auto-reset,
    time-outs terminal) from ``buf.obs[0]``, writing ``buf``'s observations, actions, log-densities,
    rewards and masks (rows 1…``n_steps`` of ``obs`` and ``mask``).  Returns how many episodes ended.

    One inference-mode block for the whole rollout; the actor's layers write into the aligned scratch
    tensors (``F.linear`` with a bias is this ``addmm`` on ``w.t()``; in-place ``tanh_``, ``normal_`` into a
    reused tensor and ``std · noise + mean`` are elementwise, so the same bits), with the per-rollout
    constants (σ, the log-density's denominator) hoisted.  The step loop reads only locals."""
    import torch

    n_steps, n_envs, several = buf.n_steps, buf.n_envs, envs.cores > 1
    obs_rows, act_rows, obs_np, act_np_buf = buf.obs_rows, buf.act_rows, buf.obs_np, buf.act_np
    logp_np, rew_np, mask_np, mean_np = buf.logp_np, buf.rew_np, buf.mask_np, buf.mean_np
    mean_out, mean_out_np, noise, mean_b = buf.mean_out, buf.mean_out_np, buf.noise, net.mean_b
    addmm, mul = torch.addmm, torch.mul
    finished_episodes = 0
    with torch.inference_mode():
        log_std = net.log_std.detach().clone()
        std = log_std.exp()
        two_var = 2.0 * (2.0 * log_std).exp()
        layers_t = [(b, w.t(), out) for (w, b), out in zip(net.actor, buf.hidden_out, strict=True)]
        mean_wt = net.mean_w.t()
        rewards, dones = np.zeros(n_envs), np.zeros(n_envs, dtype=bool)  # step t's, folded in at t + 1
        noise.normal_(generator=gen)  # step 0's noise; step t + 1's is drawn during step t (below)
        for t in range(n_steps):
            h = obs_rows[t]
            for b, wt, out in layers_t:
                h = addmm(b, h, wt, out=out).tanh_()
            mean = addmm(mean_b, h, mean_wt, out=mean_out)
            action = mul(std, noise, out=act_rows[t]).add_(mean)
            act_np = act_np_buf[t].astype(np.float64)
            if several:  # the helpers step their envs from here (a send does not wait: CPU = wall)
                wall0 = time.perf_counter()
                envs.start_step(act_np)
                sim_clock.add_busy(wall0)
            # Meanwhile, what the next actions do not need: this step's log-density inputs, the
            # next step's noise (the generator's draws keep their order: one normal_ per step, in
            # step order, nothing else draws during a rollout), the last step's rewards and ends.
            if mean_np is None:
                logp_np[t] = _rollout_log_prob(action, mean, two_var, log_std).numpy()
            else:
                mean_np[t] = mean_out_np
            if t + 1 < n_steps:
                noise.normal_(generator=gen)
            if t:
                norm.rewards_into(rewards, dones, rew_np[t - 1])
                mask_np[t] = ~dones
                finished_episodes += int(dones.sum())
            wall0, cpu0 = time.perf_counter(), time.process_time()
            raw, rewards, dones = envs.finish_step(act_np)  # ended episodes auto-reset (time-outs terminal)
            sim_clock.add(wall0, cpu0)
            norm.observations_into(raw, obs_np[t + 1], update=True)
        norm.rewards_into(rewards, dones, rew_np[n_steps - 1])
        mask_np[n_steps] = ~dones
        finished_episodes += int(dones.sum())

    if buf.mean is not None:
        with torch.inference_mode():
            logp_np[:] = _rollout_log_prob(buf.act, buf.mean, two_var, log_std).numpy()
    return finished_episodes


def compute_advantages(cfg: PPOConfig, net: Layers, buf: RolloutBuffers, value_steps: int) -> Any:
    """Advantage phase: the rollout's values into ``buf.val`` (the critic does not change during a rollout,
    so after it, in calls of ``value_steps`` steps' rows: as many as give the per-step bits here), GAE
    returns into ``buf.returns`` (IK ``RolloutStorage.compute_returns``, ``use_gae=True``, float32), and the
    advantages normalised over the whole rollout: ``(n_steps, n_envs)``."""
    import torch

    val_np, mask_np, returns_np = buf.val_np, buf.mask_np, buf.returns_np
    with torch.inference_mode():
        buf.val[:] = rollout_values(buf.obs, value_steps, net.critic, net.value_w, net.value_b)
    # Each step's ``delta = r + γ·V'·m' − V`` and ``γλ·m'`` are elementwise, so computed for the whole
    # rollout at once (the same float32 operations, each rounded alike); only the recurrence
    # ``gae = delta + γλ·m'·gae`` runs step by step, into the returns' rows, which then add ``V``.
    delta = buf.rew_np + np.float32(cfg.gamma) * val_np[1:] * mask_np[1:] - val_np[:-1]
    decay = np.float32(cfg.gamma * cfg.gae_lambda) * mask_np[1:]
    gae = np.zeros(buf.n_envs, np.float32)
    for t in reversed(range(buf.n_steps)):
        gae = np.add(delta[t], np.multiply(decay[t], gae, out=returns_np[t]), out=returns_np[t])
    returns_np += val_np[:-1]
    with torch.no_grad():
        adv = buf.returns - buf.val[:-1]
        return (adv - adv.mean()) / (adv.std() + 1e-5)


class Critic(Protocol):
    """The critic's share of :func:`update`, in this process (:class:`LocalCritic`) or in the first env helper
    (:class:`SplitCritic`); each also owns the step of ``learner``, the optimiser of this process's
    parameters, since a minibatch's backward pass and clipped step depend on where the critic is."""

    def begin_update(self, lr: float, obs: Any, old_values: Any, returns: Any, perms: list[Any]) -> None:
        """An update at learning rate ``lr`` over the rollout's ``obs`` ``(N, obs_dim)``, ``old_values`` and
        ``returns`` ``(N,)`` (``N = n_steps · n_envs``), minibatches in the order of ``perms`` (one ``(N,)``
        index permutation per epoch)."""

    def forward(self, x: Any) -> None:
        """The critic's forward pass over the next minibatch's rows ``x`` ``(b, obs_dim)``, before the actor's."""

    def minibatch_step(self, idx: Any, action_loss: Any, entropy: Any) -> None:
        """The minibatch ``idx`` ``(b,)``: the backward pass of the loss ``vf · value loss + action loss −
        ent · entropy`` (0-d tensors), ``clip_grad_norm_``'s coefficient over every parameter, Adam."""

    def end_update(self) -> None:
        """The update's critic in this process's ``Layers``, for the next rollout's values."""


class LocalCritic:
    """The critic in this process: a minibatch's values here, its value loss joins the actor's loss, and one
    backward pass and one clipped step of ``learner`` (:class:`~.ppo_critic.LearnerHalf` over every
    parameter) follow."""

    def __init__(self, learner: LearnerHalf, net: Layers, cfg: PPOConfig) -> None:
        self.learner, self.net = learner, net
        self.clip_range, self.clip_value_loss = cfg.clip_range, cfg.clip_value_loss
        self.vf_coef, self.ent_coef, self.max_grad_norm = cfg.vf_coef, cfg.ent_coef, cfg.max_grad_norm
        self._old_values: Any = None
        self._returns: Any = None
        self._values: Any = None

    def begin_update(self, lr: float, obs: Any, old_values: Any, returns: Any, perms: list[Any]) -> None:
        self.learner.set_lr(lr)
        self._old_values, self._returns = old_values, returns

    def forward(self, x: Any) -> None:
        """V of the rows ``x``: ``(b,)``, kept for the minibatch's value loss."""
        net = self.net
        self._values = _mlp_value(x, net.critic, net.value_w, net.value_b)

    def minibatch_step(self, idx: Any, action_loss: Any, entropy: Any) -> None:
        """One backward pass of the whole loss, then one clipped step over every parameter."""
        import torch

        learner = self.learner
        learner.zero_grad()
        value_loss = clipped_value_loss(self._values, self._old_values[idx], self._returns[idx], self.clip_range,
                                        self.clip_value_loss)
        (value_loss * self.vf_coef + action_loss - entropy * self.ent_coef).backward()
        with torch.no_grad():
            learner.clipped_step(clip_coefficient(learner.grad_norms(), self.max_grad_norm))

    def end_update(self) -> None:
        """Nothing: the rollout's values come from the parameters this process has just stepped."""


class SplitCritic:
    """The critic half in the first env helper (:class:`~.ppo_envs.RemoteCritic`, :mod:`.ppo_critic`): it does
    each minibatch's value loss, backward pass and Adam step there while ``learner`` (the actor's
    :class:`~.ppo_critic.LearnerHalf`) does the actor's here; the halves exchange per-tensor gradient norms
    and both compute the clip coefficient from all of them (``gather``: :func:`combined_coefficient`'s).
    After the update the helper's critic weights come back into ``net``'s critic for the rollout's values."""

    def __init__(self, remote: RemoteCritic, learner: LearnerHalf, net: Layers, gather: list[int],
                 cfg: PPOConfig) -> None:
        self.remote, self.learner, self.gather = remote, learner, gather
        self.weights = [*net.critic, (net.value_w, net.value_b)]
        self.ent_coef, self.max_grad_norm = cfg.ent_coef, cfg.max_grad_norm

    def begin_update(self, lr: float, obs: Any, old_values: Any, returns: Any, perms: list[Any]) -> None:
        """Both halves' rate; the helper gets the rollout's observations, values, returns and the order."""
        self.learner.set_lr(lr)
        self.remote.begin_update(lr, obs, old_values, returns, perms)

    def forward(self, x: Any) -> None:
        """Nothing: the helper computes V of the minibatch's rows from the rollout it was sent."""

    def minibatch_step(self, idx: Any, action_loss: Any, entropy: Any) -> None:
        """The backward pass of the loss's last two terms (the actor's gradients; the helper's value loss gives
        the critic's), the exchange of per-tensor norms, the actor's clipped step."""
        import torch

        learner = self.learner
        learner.zero_grad()
        (action_loss - entropy * self.ent_coef).backward()
        actor_norms = learner.grad_norms()
        self.remote.send_norms(actor_norms)  # the helper computes the same coefficient from them
        with torch.no_grad():  # clip_grad_norm_'s coefficient: every tensor, in parameter order
            coef = combined_coefficient(actor_norms, self.remote.minibatch_norms(), self.gather, self.max_grad_norm)
        learner.clipped_step(coef)

    def end_update(self) -> None:
        """The helper's updated critic weights into this process's critic, for the next rollout's values."""
        self.remote.end_update(self.weights)


def update(cfg: PPOConfig, net: Layers, critic: Critic, buf: RolloutBuffers, adv: Any,
           lr: float, gen: Any) -> None:
    """Update phase (IK ``algo/ppo.py``): ``n_epochs`` random permutations of the rollout (drawn from
    ``gen`` up front), each cut into minibatches of ``batch_size``; per minibatch the clipped surrogate and
    the entropy bonus of the actor, and ``critic``'s value loss and clipped Adam step at rate ``lr``."""
    import torch
    from torch.nn import functional as F

    b_obs = buf.obs[:-1].reshape(-1, buf.obs_dim)
    b_act = buf.act.reshape(-1, buf.act_dim)
    b_logp, b_val = buf.logp.reshape(-1), buf.val[:-1].reshape(-1)
    b_ret, b_adv = buf.returns.reshape(-1), adv.reshape(-1)
    perms = [torch.randperm(cfg.steps_per_update, generator=gen) for _ in range(cfg.n_epochs)]
    critic.begin_update(lr, b_obs, b_val, b_ret, perms)
    bs, n_mb, log_std = cfg.batch_size, cfg.steps_per_update // cfg.batch_size, net.log_std
    for perm in perms:
        for k in range(n_mb):
            idx = perm[k * bs:(k + 1) * bs]
            x = b_obs[idx]
            critic.forward(x)
            h = x
            for w, b in net.actor:
                h = torch.tanh(F.linear(h, w, b))
            new_logp = _log_prob(F.linear(h, net.mean_w, net.mean_b), log_std, b_act[idx])
            entropy = (0.5 + _LOG_SQRT_2PI + log_std).sum()
            ratio = torch.exp(new_logp - b_logp[idx])
            surr1 = ratio * b_adv[idx]
            surr2 = torch.clamp(ratio, 1.0 - cfg.clip_range, 1.0 + cfg.clip_range) * b_adv[idx]
            action_loss = -torch.min(surr1, surr2).mean()
            critic.minibatch_step(idx, action_loss, entropy)
    critic.end_update()


class Evaluations:
    """A run's deterministic evaluations (E1 ``run.py``): the policy frozen at an update (the actor's weights
    and the observation statistics, :func:`policy_bytes` with ``meta``) waits until there is one for each
    process (this one and each env helper), which then run side by side, one episode each from
    ``episode_seed``; an episode depends only on its frozen policy, so the curve and the best policy are
    those of running each at its update."""

    def __init__(self, envs: TrainingEnvs, norm: Normalizer, module: Any, cfg: PPOConfig, meta: dict[str, Any],
                 episode_seed: int, eval_clock: Clock) -> None:
        from torch import nn

        self.envs, self.norm, self.module, self.cfg, self.meta = envs, norm, module, cfg, meta
        self.episode_seed, self.eval_clock = episode_seed, eval_clock
        self.actor_layers = [str(i) for i, m in enumerate(module.actor) if isinstance(m, nn.Linear)]
        self.curve: list[list[float]] = []
        """``[[update j, deterministic return], ...]`` in update order."""
        self.best: tuple[float, bytes] | None = None
        """The best return so far and its policy's bytes (the first of equal returns)."""
        self.env_steps = 0
        self.pending: list[tuple[int, bytes]] = []
        """Evaluations due but not yet run: ``(update j, the policy's bytes at j)``, in update order."""

    def due(self, j: int, finished_episodes: int) -> bool:
        """After update ``j``: ``j % eval_interval == 0`` and more than one finished training episode, or the
        last update when no other was evaluated."""
        cfg = self.cfg
        return ((j % cfg.eval_interval == 0 and finished_episodes > 1)
                or (j == cfg.last_update and not self.curve and not self.pending))

    def add(self, j: int) -> None:
        """Freeze the deterministic policy at update ``j`` (with the observation statistics) for one episode."""
        cfg, module = self.cfg, self.module
        mean, var = self.norm.obs_rms.mean.copy(), self.norm.obs_rms.var.copy()
        actor = {f"{name}": p.detach().numpy().copy() for name, p in module.actor.state_dict().items()}
        actor |= {f"mean_head.{k}": v.detach().numpy().copy() for k, v in module.mean_head.state_dict().items()}
        meta = {"actor_layers": self.actor_layers, "normalize_observations": cfg.normalize_observations,
                "clip_obs": cfg.clip_obs, "action_offset": cfg.action_offset, "update": j, **self.meta}
        self.pending.append((j, policy_bytes(actor, mean, var, meta)))
        if len(self.pending) >= self.envs.cores:
            self.run_pending()

    def run_pending(self) -> None:
        """The pending evaluations' episodes; their returns join the curve in update order."""
        if not self.pending:
            return
        wall0, cpu0 = time.perf_counter(), time.process_time()
        try:
            outcomes = self.envs.episodes([data for _, data in self.pending], self.episode_seed)
        finally:
            self.eval_clock.add(wall0, cpu0)
        for (j, data), (total, steps) in zip(self.pending, outcomes, strict=True):
            self.curve.append([j, total])
            self.env_steps += steps
            if self.best is None or total > self.best[0]:
                self.best = (total, data)
        self.pending.clear()


def train(cfg: PPOConfig, body: Body, task: str, size: int, seed: int, sim_clock: Clock,
          eval_clock: Clock, cores: int = 1, split_learner: bool | None = None) -> TrainResult:
    """Train a controller for ``body`` with E1's PPO; see the module docstring for every detail.

    Each update is three phases over one :class:`RolloutBuffers`: :func:`collect_rollout`,
    :func:`compute_advantages`, :func:`update` (with the critic behind one interface: :class:`LocalCritic`
    or :class:`SplitCritic`), then maybe an evaluation.

    Bit for bit the loop of :mod:`.ppo_reference` (same curve, same policy bytes; tested), written for
    speed: the envs are :class:`~autorobotist.tasks.fused.FusedEnv` (the upstream step without the
    wrapper layers), the rollout actor runs in one ``inference_mode`` block per rollout as ``addmm`` on
    the transposed weights into reused scratch tensors (``F.linear``'s own call) with in-place ``tanh_``
    and the per-rollout constants (σ, the log-density's denominator) hoisted, the
    actions' log-densities are computed once per rollout where :func:`rollout_log_prob_batches` says
    that gives the per-step bits, the rollout's critic values after it in calls of
    :func:`rollout_value_steps` steps' rows, the rollout storage is written through numpy views, GAE runs in
    numpy float32 (the same float32 operations in the same order), and Adam is :class:`FlatAdam` where
    its self-check passes.  With ``cores > 1`` the training envs are stepped on that many cores
    (:mod:`.ppo_envs`) and, with
    ``split_learner`` (default: runs of :data:`SPLIT_LEARNER_MIN_UPDATES` updates or more), each
    minibatch's critic half runs in the first helper beside the actor's half here (:class:`SplitCritic`),
    and the evaluation episodes wait until there is one for each process, which then run side by side
    (each depends only on its frozen policy); the result is the same bit for bit.
    """
    import torch

    from autorobotist.evaluation.protocols.ppo_envs import TrainingEnvs

    gen = torch.Generator().manual_seed(int(seed))
    n_envs, n_steps = cfg.n_envs, cfg.n_steps

    if split_learner is None:
        split_learner = cfg.n_updates >= SPLIT_LEARNER_MIN_UPDATES
    split_learner = bool(split_learner) and type(cores) is int and min(cores, n_envs) > 1
    envs = TrainingEnvs(task, size, body, cfg.action_offset, n_envs, cores, critic=split_learner)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    raw = envs.reset([seed + i for i in range(n_envs)]).astype(np.float64)
    sim_clock.add(wall0, cpu0)
    obs_dim, act_dim = raw.shape[1], envs.local.envs[0].low.shape[0]
    norm = Normalizer(obs_dim, n_envs, cfg, native_kernels(n_envs, obs_dim, cfg))

    module = _build_actor_critic(obs_dim, act_dim, cfg, gen)
    named = list(module.named_parameters())
    params = [p for _, p in named]
    flat_adam = FlatAdam.matches_torch([tuple(p.shape) for p in params], cfg.learning_rate, cfg.adam_eps)
    # One core: one optimiser over every parameter.  Several: the learner in two halves (ppo_critic), the
    # actor's here and the critic's in the first env helper, beside it.
    actor_pos, critic_pos = split_names([n for n, _ in named])
    learner = LearnerHalf([params[i] for i in actor_pos] if split_learner else params, cfg.learning_rate,
                          cfg.adam_eps, flat_adam)
    order = {pos: k for k, pos in enumerate([*actor_pos, *critic_pos])}
    gather = [order[i] for i in range(len(params))]
    """Parameter ``i``'s norm's index in ``[*actor norms, *critic norms]`` (the split learner)."""
    net = Layers.of(module)
    value_steps = rollout_value_steps(n_steps, n_envs, obs_dim, tuple(cfg.net_arch))
    buf = RolloutBuffers(n_steps, n_envs, obs_dim, act_dim, cfg.net_arch)
    norm.observations_into(raw, buf.obs_np[0], update=True)
    critic: Critic
    if split_learner:  # the critic half moves into the first helper, with its initial weights
        critic = SplitCritic(envs.host_critic(
            {n: p.detach().numpy().copy() for n, p in named if n.startswith(CRITIC_PARAMS)},
            {"n_hidden": len(cfg.net_arch), "lr": cfg.learning_rate, "eps": cfg.adam_eps, "flat": flat_adam,
             "clip_range": cfg.clip_range, "clip_value_loss": cfg.clip_value_loss, "vf_coef": cfg.vf_coef},
            cfg.batch_size, gather, cfg.max_grad_norm), learner, net, gather, cfg)
    else:
        critic = LocalCritic(learner, net, cfg)

    evals = Evaluations(envs, norm, module, cfg, {"task": task, "size": size, "body_hash": body.hash, "seed": seed},
                        seed + 1000, eval_clock)
    finished_episodes = 0
    clean = False
    try:
        for j in range(cfg.n_updates):
            finished_episodes += collect_rollout(envs, norm, net, buf, gen, sim_clock)
            adv = compute_advantages(cfg, net, buf, value_steps)
            update(cfg, net, critic, buf, adv, cfg.learning_rate_at(j), gen)
            buf.carry_over()
            if evals.due(j, finished_episodes):
                evals.add(j)
        evals.run_pending()
        clean = True
    finally:
        envs.close(keep=clean)  # a clean run hands its helpers back for this process's next run
        # the helpers' CPU: their env steps to the simulation clock, their evaluation episodes to that clock
        sim_clock.cpu += envs.helper_cpu_s - envs.helper_critic_cpu_s - envs.helper_eval_cpu_s
        eval_clock.cpu += envs.helper_eval_cpu_s
    assert evals.best is not None
    return TrainResult(evals.curve, cfg.n_updates * cfg.steps_per_update, evals.env_steps, evals.best[1],
                       envs.helper_cpu_s)


# ---------------------------------------------------------------------------------------------
# The protocols
# ---------------------------------------------------------------------------------------------
class ShortPPOProtocol(FitnessProtocol):
    """``ppo-short``: the paper's PPO recipe with a configurable (default small) budget."""

    name = "ppo-short"
    summary = "PPO, EvoGym 1.0's recipe, with a short budget (screening; not the paper's budget)"
    multi_core = True
    """Its training envs are stepped on the evaluation's cores (:mod:`.ppo_envs`)."""
    version = 2
    """1: sb3 defaults on EvoGym 2.0 (no offset, no normalisation; withdrawn); 2: EvoGym 1.0's recipe."""
    Config = ShortPPOConfig

    V1_FIELDS = frozenset({
        "total_timesteps", "n_envs", "n_steps", "batch_size", "n_epochs", "learning_rate", "lr_schedule",
        "clip_range", "gamma", "gae_lambda", "ent_coef", "vf_coef", "max_grad_norm", "net_arch", "eval_interval",
        "normalize_observations",
    })
    """Every field of a version-1 parameter record (written in full, without a ``version`` key)."""

    @classmethod
    def from_params(cls, params: dict[str, Any] | None = None) -> FitnessProtocol:
        if params and "version" not in params and set(params) == cls.V1_FIELDS:
            params = {**params, "version": 1}  # a record of the withdrawn recipe: refused below
        return super().from_params(params)

    @staticmethod
    def versions() -> dict[str, str]:
        import torch

        return {**FitnessProtocol.versions(), "torch": torch.__version__}

    def evaluate(self, body: Body, task: str, size: int, seed: int) -> Outcome:
        import torch

        cfg: PPOConfig = self.config
        sim_clock, eval_clock = Clock(), Clock()
        previous_threads = torch.get_num_threads()
        torch.set_num_threads(1)
        t_start, cpu_start = time.perf_counter(), time.process_time()
        try:
            result = train(cfg, body, task, size, seed, sim_clock, eval_clock, cores=self.cores)
        finally:
            wall, cpu = time.perf_counter() - t_start, time.process_time() - cpu_start
            torch.set_num_threads(previous_threads)
        cpu += result.helper_cpu_s

        best_update, fitness = max(result.curve, key=lambda ur: ur[1])  # first of equal maxima
        details = self.record(seed)
        details.update(
            {
                "env_steps": result.env_steps,
                "eval_env_steps": result.eval_env_steps,
                "n_updates": cfg.n_updates,
                "eval_curve": result.curve,
                "best_update": int(best_update),
                "wall_s": round(wall, 3),
                "sim_s": round(sim_clock.seconds, 3),
                "eval_s": round(eval_clock.seconds, 3),
                "learner_s": round(wall - sim_clock.seconds - eval_clock.seconds, 3),
                "cpu_s": round(cpu, 3),
                "sim_cpu_s": round(sim_clock.cpu, 3),
                "eval_cpu_s": round(eval_clock.cpu, 3),
                "cores": self.cores,
            }
        )
        return Outcome(float(fitness), result.env_steps, details, artifacts={"policy": result.policy})


class PaperPPOProtocol(ShortPPOProtocol):
    """``paper``: EvoGym 1.0's PPO at the paper's budget (512k steps); its parameters cannot be changed."""

    name = "paper"
    summary = "PPO, EvoGym 1.0's recipe at the paper's budget (Appendix B; 1001 updates, 512,512 steps)"
    Config = PPOConfig

    @classmethod
    def from_params(cls, params: dict[str, Any] | None = None) -> FitnessProtocol:
        proto = super().from_params(params)
        fixed = cls.Config()
        changed = {
            f.name: getattr(proto.config, f.name)
            for f in dataclasses.fields(cls.Config)
            if getattr(proto.config, f.name) != getattr(fixed, f.name)
        }
        if changed:
            raise ValueError(
                f"protocol {cls.name!r} is fixed to its recipe's values; cannot change {sorted(changed)} "
                f"(got {changed}); use 'ppo-short' for a different budget or hyperparameters"
            )
        return proto


@dataclass
class PaperDecayConfig(PPOConfig):
    """The ``paper`` recipe with the learning rate of the paper's Appendix B table: linear to 0 over the run."""

    lr_schedule: str = "linear-to-zero"
    """``"linear-to-zero"``: 2.5e-4 at update 0, falling by 2.5e-4/1001 per update (0 after the last)."""


class PaperDecayPPOProtocol(PaperPPOProtocol):
    """``paper-decay``: ``paper`` with the learning rate decayed linearly to 0 over its 1001 updates.

    Appendix B of the paper states "linear decay to 0" over 512,000 steps; EvoGym 1.0's code, which
    produced the paper's numbers, decays over its 10M-step default horizon, so ``paper``'s rate stays
    within 5 % of 2.5e-4.  Everything else (loop, seeds, bit-for-bit guarantees) is ``paper``'s; only
    the rate given to Adam before each update differs, and the protocol name keys its cached results.
    """

    name = "paper-decay"
    summary = ("PPO, EvoGym 1.0's recipe at the paper's budget, learning rate linear to 0 over the run "
               "(Appendix B's table)")
    Config = PaperDecayConfig


__all__ = [
    "ActionOffset",
    "Clock",
    "FlatAdam",
    "Normalizer",
    "PPOConfig",
    "PaperDecayConfig",
    "PaperDecayPPOProtocol",
    "PaperPPOProtocol",
    "PolicyController",
    "RunningMeanStd",
    "ShortPPOConfig",
    "ShortPPOProtocol",
    "TimedEnv",
    "clip_floats",
    "mean_var",
    "normalize_obs",
    "policy_bytes",
    "run_episode",
    "train",
]
