"""The straightforward ``paper`` / ``ppo-short`` training loop: the executable specification of
:func:`autorobotist.evaluation.protocols.ppo.train`.

It is the plain form of the loop (gymnasium-wrapped envs stepped one by one, ``nn.Module`` calls,
torch storage), kept as it is so that the fast loop is tested
against it bit for bit (same curve, same policy bytes: ``tests/evaluation/test_ppo_fast.py``) and
benchmarked against it side by side (``bench/bench_ppo_speed.py``).  Production code never calls it.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from autorobotist.design.body import Body
from autorobotist.evaluation.protocols.ppo import (
    ActionOffset,
    Normalizer,
    PolicyController,
    PPOConfig,
    TrainResult,
    policy_bytes,
)
from autorobotist.evaluation.protocols.ppo_timing import Clock, TimedEnv

# The recipe's own pieces, written here rather than imported from the fast loop, so that a change to the fast
# loop's versions of them shows up as a difference in tests/evaluation/test_ppo_fast.py instead of passing on
# both sides.
LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
"""log √(2π): the Gaussian density's constant."""


def actor_critic(obs_dim: int, act_dim: int, cfg: PPOConfig, gen: Any) -> Any:
    """IK's ``MLPBase`` + ``DiagGaussian``: separate tanh MLPs (``cfg.net_arch``) for the actor and the
    critic, a value head and an action-mean head, and a state-independent ``log_std`` (shape
    ``(act_dim,)``, zeros).  Orthogonal weights drawn from ``gen`` in module order (actor, critic, value
    head, mean head), gains √2, √2, √2 and ``cfg.action_head_gain``; zero biases."""
    import torch
    from torch import nn

    def tanh_mlp() -> nn.Sequential:
        layers: list[nn.Module] = []
        width = obs_dim
        for hidden in cfg.net_arch:
            layers += [nn.Linear(width, hidden), nn.Tanh()]
            width = hidden
        return nn.Sequential(*layers)

    net = nn.Module()
    net.actor = tanh_mlp()
    net.critic = tanh_mlp()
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


def gaussian_log_prob(mean: Any, log_std: Any, actions: Any) -> Any:
    """log N(actions; mean, exp(log_std)²) summed over the action dimension: ``(batch,)`` from
    ``(batch, act_dim)`` inputs, with the variance written as ``exp(2 log σ)``."""
    return (-((actions - mean) ** 2) / (2.0 * (2.0 * log_std).exp()) - log_std - LOG_SQRT_2PI).sum(-1)


def train_reference(cfg: PPOConfig, body: Body, task: str, size: int, seed: int, sim_clock: Clock,
          eval_clock: Clock) -> TrainResult:
    """Train a controller for ``body`` with E1's PPO, the reference way (see the module docstring)."""
    import torch
    from torch import nn

    from autorobotist.tasks.envs import make_env

    gen = torch.Generator().manual_seed(int(seed))
    n_envs, n_steps = cfg.n_envs, cfg.n_steps

    def make(clock: Clock) -> gym.Env:
        return ActionOffset(TimedEnv(make_env(task, size, body), clock), cfg.action_offset)

    envs = [make(sim_clock) for _ in range(n_envs)]
    raw = np.stack([env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]).astype(np.float64)
    obs_dim, act_dim = raw.shape[1], envs[0].action_space.shape[0]
    norm = Normalizer(obs_dim, n_envs, cfg)

    net = actor_critic(obs_dim, act_dim, cfg, gen)
    params = list(net.parameters())
    optimizer = torch.optim.Adam(params, lr=cfg.learning_rate, eps=cfg.adam_eps)
    actor_layers = [str(i) for i, m in enumerate(net.actor) if isinstance(m, nn.Linear)]

    # Rollout storage, IK layout: index t of obs/values/masks is the state before step t.
    obs_buf = torch.zeros(n_steps + 1, n_envs, obs_dim)
    act_buf = torch.zeros(n_steps, n_envs, act_dim)
    logp_buf = torch.zeros(n_steps, n_envs)
    val_buf = torch.zeros(n_steps + 1, n_envs)
    rew_buf = torch.zeros(n_steps, n_envs)
    mask_buf = torch.ones(n_steps + 1, n_envs)
    obs_buf[0] = torch.as_tensor(norm.observations(raw, update=True), dtype=torch.float32)

    curve: list[list[float]] = []
    best: tuple[float, bytes] | None = None
    finished_episodes = 0
    eval_steps = 0
    n_mb = cfg.steps_per_update // cfg.batch_size

    def evaluate(j: int) -> None:
        """One deterministic episode on a fresh env with the frozen observation statistics; raw return."""
        nonlocal eval_steps, best
        env = make(eval_clock)
        mean, var = norm.obs_rms.mean.copy(), norm.obs_rms.var.copy()
        actor = {f"{name}": p.detach().numpy().copy() for name, p in net.actor.state_dict().items()}
        actor |= {f"mean_head.{k}": v.detach().numpy().copy() for k, v in net.mean_head.state_dict().items()}
        meta = {"actor_layers": actor_layers, "normalize_observations": cfg.normalize_observations,
                "clip_obs": cfg.clip_obs, "action_offset": cfg.action_offset, "update": j,
                "task": task, "size": size, "body_hash": body.hash, "seed": seed}
        controller_bytes = policy_bytes(actor, mean, var, meta)
        controller = PolicyController(controller_bytes)
        try:
            obs, _ = env.reset(seed=seed + 1000)
            total = 0.0
            while True:
                # the controller's own offset is applied by ActionOffset here: pass the policy action
                obs, reward, terminated, truncated, _ = env.step(controller.policy_action(np.asarray(obs)))
                total += float(reward)
                eval_steps += 1
                if terminated or truncated:
                    break
        finally:
            env.close()
        curve.append([j, total])
        if best is None or total > best[0]:
            best = (total, controller_bytes)

    try:
        for j in range(cfg.n_updates):
            for group in optimizer.param_groups:
                group["lr"] = cfg.learning_rate_at(j)

            # ---- rollout: n_steps on each env, auto-reset at episode ends --------------------------
            for t in range(n_steps):
                with torch.no_grad():
                    x = obs_buf[t]
                    value = net.value_head(net.critic(x)).squeeze(-1)
                    mean = net.mean_head(net.actor(x))
                    std = net.log_std.exp()
                    action = mean + std * torch.randn(mean.shape, generator=gen)
                    logp = gaussian_log_prob(mean, net.log_std, action)
                act_np = action.numpy().astype(np.float64)
                rewards = np.zeros(n_envs)
                dones = np.zeros(n_envs, dtype=bool)
                for i, env in enumerate(envs):
                    o, r, terminated, truncated, _ = env.step(act_np[i])
                    if terminated or truncated:  # time-outs are terminal, as in E1
                        dones[i] = True
                        finished_episodes += 1
                        o, _ = env.reset()
                    raw[i] = o
                    rewards[i] = r
                x_next = norm.observations(raw, update=True)
                r_train = norm.rewards(rewards, dones)
                obs_buf[t + 1] = torch.from_numpy(x_next.astype(np.float32))
                act_buf[t] = action
                logp_buf[t] = logp
                val_buf[t] = value
                rew_buf[t] = torch.from_numpy(r_train.astype(np.float32))
                mask_buf[t + 1] = torch.from_numpy((~dones).astype(np.float32))

            # ---- GAE returns (IK RolloutStorage.compute_returns, use_gae=True) -------------------
            with torch.no_grad():
                val_buf[n_steps] = net.value_head(net.critic(obs_buf[n_steps])).squeeze(-1)
                returns = torch.zeros(n_steps, n_envs)
                gae = torch.zeros(n_envs)
                for t in reversed(range(n_steps)):
                    delta = rew_buf[t] + cfg.gamma * val_buf[t + 1] * mask_buf[t + 1] - val_buf[t]
                    gae = delta + cfg.gamma * cfg.gae_lambda * mask_buf[t + 1] * gae
                    returns[t] = gae + val_buf[t]
                adv = returns - val_buf[:-1]
                adv = (adv - adv.mean()) / (adv.std() + 1e-5)  # over the whole rollout

            # ---- PPO update (IK algo/ppo.py) ----------------------------------------------------
            b_obs = obs_buf[:-1].reshape(-1, obs_dim)
            b_act = act_buf.reshape(-1, act_dim)
            b_logp, b_val = logp_buf.reshape(-1), val_buf[:-1].reshape(-1)
            b_ret, b_adv = returns.reshape(-1), adv.reshape(-1)
            for _ in range(cfg.n_epochs):
                perm = torch.randperm(cfg.steps_per_update, generator=gen)
                for k in range(n_mb):
                    idx = perm[k * cfg.batch_size:(k + 1) * cfg.batch_size]
                    x = b_obs[idx]
                    values = net.value_head(net.critic(x)).squeeze(-1)
                    new_logp = gaussian_log_prob(net.mean_head(net.actor(x)), net.log_std, b_act[idx])
                    entropy = (0.5 + LOG_SQRT_2PI + net.log_std).sum()
                    ratio = torch.exp(new_logp - b_logp[idx])
                    surr1 = ratio * b_adv[idx]
                    surr2 = torch.clamp(ratio, 1.0 - cfg.clip_range, 1.0 + cfg.clip_range) * b_adv[idx]
                    action_loss = -torch.min(surr1, surr2).mean()
                    if cfg.clip_value_loss:
                        v_clipped = b_val[idx] + (values - b_val[idx]).clamp(-cfg.clip_range, cfg.clip_range)
                        value_loss = 0.5 * torch.max((values - b_ret[idx]).pow(2),
                                                     (v_clipped - b_ret[idx]).pow(2)).mean()
                    else:
                        value_loss = 0.5 * (b_ret[idx] - values).pow(2).mean()
                    optimizer.zero_grad()
                    (value_loss * cfg.vf_coef + action_loss - entropy * cfg.ent_coef).backward()
                    nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                    optimizer.step()
            obs_buf[0] = obs_buf[n_steps]
            mask_buf[0] = mask_buf[n_steps]

            # ---- evaluation (E1 run.py: j % eval_interval == 0 and > 1 finished episode) ---------
            if (j % cfg.eval_interval == 0 and finished_episodes > 1) or (j == cfg.last_update and not curve):
                evaluate(j)
    finally:
        for env in envs:
            env.close()
    assert best is not None
    return TrainResult(curve, cfg.n_updates * cfg.steps_per_update, eval_steps, best[1])


__all__ = ["train_reference"]
