"""The learner split in two halves (``ppo_critic``) does the one-backward update bit for bit, in-process
and with the critic half in an env helper; a helper that fails or dies mid-update is one clear error."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from autorobotist.design.samples import sample
from autorobotist.evaluation.protocols.ppo import (
    Clock,
    FlatAdam,
    PPOConfig,
    ShortPPOConfig,
    _build_actor_critic,
    _log_prob,
    train,
)
from autorobotist.evaluation.protocols.ppo_critic import (
    CRITIC_PARAMS,
    CriticHost,
    CriticLearner,
    LearnerHalf,
    clip_coefficient,
    clipped_value_loss,
    combined_coefficient,
    split_names,
)
from autorobotist.evaluation.protocols.ppo_envs import norms_from_bytes, norms_to_bytes

OBS, ACT, N = 11, 3, 64


def _data(seed: int = 0) -> tuple[torch.Tensor, ...]:
    gen = torch.Generator().manual_seed(seed)
    obs = torch.randn(N, OBS, generator=gen)
    act = torch.randn(N, ACT, generator=gen)
    old_logp = torch.randn(N, generator=gen) - 3.0
    old_val = torch.randn(N, generator=gen)
    ret = old_val + 0.3 * torch.randn(N, generator=gen)
    adv = torch.randn(N, generator=gen)
    return obs, act, old_logp, old_val, ret, adv


def _actor_loss(net, x, act, old_logp, adv, cfg):
    h = x
    for m in net.actor:
        h = m(h)
    logp = _log_prob(net.mean_head(h), net.log_std, act)
    ratio = torch.exp(logp - old_logp)
    surr = torch.min(ratio * adv, torch.clamp(ratio, 1 - cfg.clip_range, 1 + cfg.clip_range) * adv)
    entropy = (0.5 + 0.5 * np.log(2 * np.pi) + net.log_std).sum()
    return -surr.mean() - entropy * cfg.ent_coef


def _critic_values(net, x):
    h = x
    for m in net.critic:
        h = m(h)
    return net.value_head(h).squeeze(-1)


@pytest.mark.parametrize("flat", [True, False])
def test_the_split_update_is_the_one_backward_update_bit_for_bit(flat):
    """Eight minibatch steps: one loss, one backward, ``clip_grad_norm_``, one Adam (the reference) against
    the actor half here and a :class:`CriticHost` (the critic half, as a helper runs it): same weights."""
    cfg = PPOConfig()
    ref = _build_actor_critic(OBS, ACT, cfg, torch.Generator().manual_seed(5))
    mine = _build_actor_critic(OBS, ACT, cfg, torch.Generator().manual_seed(5))
    named = list(mine.named_parameters())
    actor_pos, critic_pos = split_names([n for n, _ in named])
    assert [named[i][0] for i in critic_pos] == ["critic.0.weight", "critic.0.bias", "critic.2.weight",
                                                 "critic.2.bias", "value_head.weight", "value_head.bias"]
    params = [p for _, p in named]
    order = {pos: k for k, pos in enumerate([*actor_pos, *critic_pos])}
    ref_opt = torch.optim.Adam(ref.parameters(), lr=3e-3, eps=cfg.adam_eps)
    actor = LearnerHalf([params[i] for i in actor_pos], 3e-3, cfg.adam_eps, flat)
    state = {n: p.detach().numpy().copy() for n, p in named if n.startswith(CRITIC_PARAMS)}
    gather = [order[i] for i in range(len(params))]
    host = CriticHost(CriticLearner(state, 2, 3e-3, cfg.adam_eps, flat, cfg.clip_range, True, cfg.vf_coef), 16,
                      gather, 1e-3)
    obs, act, old_logp, old_val, ret, adv = _data()
    perms = [torch.randperm(N, generator=torch.Generator().manual_seed(e)) for e in range(2)]
    host.begin_update(3e-3, obs, old_val, ret, perms)
    for perm in perms:
        for k in range(N // 16):
            idx = perm[k * 16:(k + 1) * 16]
            ref_opt.zero_grad()
            value_loss = clipped_value_loss(_critic_values(ref, obs[idx]), old_val[idx], ret[idx], cfg.clip_range,
                                            True)
            (value_loss * cfg.vf_coef + _actor_loss(ref, obs[idx], act[idx], old_logp[idx], adv[idx], cfg)).backward()
            torch.nn.utils.clip_grad_norm_(list(ref.parameters()), 1e-3)  # small: the clip scales every step
            ref_opt.step()

            actor.zero_grad()
            _actor_loss(mine, obs[idx], act[idx], old_logp[idx], adv[idx], cfg).backward()
            actor_norms = actor.grad_norms()
            critic_norms = host.minibatch_norms()
            norms = [*actor_norms, *critic_norms]
            with torch.no_grad():
                coef = clip_coefficient([norms[order[i]] for i in range(len(params))], 1e-3)
                # the helper's coefficient, from the norms as they travel (float32 bytes): the same bits
                sent = norms_from_bytes(norms_to_bytes(actor_norms))
                helper_coef = combined_coefficient(sent, critic_norms, gather, 1e-3)
                assert helper_coef.numpy().tobytes() == coef.numpy().tobytes()
            assert float(coef) < 1.0
            host.clipped_step(sent)
            actor.clipped_step(coef)
    assert host.minibatches_left == 0
    ref_named = dict(ref.named_parameters())
    for name, p in named:
        if not name.startswith(CRITIC_PARAMS):
            assert p.detach().numpy().tobytes() == ref_named[name].detach().numpy().tobytes(), name
    critic_ref = np.concatenate([ref_named[named[i][0]].detach().numpy().reshape(-1) for i in critic_pos])
    assert host.weights().tobytes() == critic_ref.tobytes()
    assert not np.array_equal(critic_ref, np.concatenate([v.reshape(-1) for v in state.values()]))  # it learnt


def test_two_cores_with_torch_adam_give_the_one_core_result(monkeypatch):
    """Where FlatAdam's self-check fails, both halves use torch's Adam (the helper is told so): still the
    1-core result bit for bit."""
    monkeypatch.setattr(FlatAdam, "matches_torch", staticmethod(lambda *a, **k: False))
    cfg = ShortPPOConfig(total_timesteps=512 * 3, eval_interval=1)
    one = train(cfg, sample("biped"), "Walker-v0", 5, 4, Clock(), Clock(), cores=1)
    two = train(cfg, sample("biped"), "Walker-v0", 5, 4, Clock(), Clock(), cores=2, split_learner=True)
    assert one.curve and two.curve == one.curve and two.policy == one.policy


def test_a_helper_that_dies_mid_update_is_one_clear_error(monkeypatch):
    """The helper hosting the critic half is killed during an update: the learner raises a RuntimeError
    saying so (no hang), and no helper is left running."""
    from autorobotist.evaluation.protocols import ppo_envs

    started: list = []
    real = ppo_envs.RemoteCritic.begin_update

    def begin_then_kill(self, *args, **kwargs):
        real(self, *args, **kwargs)
        started.append(self.remote.proc)
        self.remote.proc.kill()

    monkeypatch.setattr(ppo_envs.RemoteCritic, "begin_update", begin_then_kill)
    cfg = ShortPPOConfig(total_timesteps=512, eval_interval=1)
    with pytest.raises(RuntimeError, match=r"PPO env helper process died \(exit code -9\)"):
        train(cfg, sample("biped"), "Walker-v0", 5, 0, Clock(), Clock(), cores=2, split_learner=True)
    assert started and all(p.poll() is not None for p in started)
