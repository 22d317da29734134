"""The critic half of PPO's update, so that it can run beside the actor's on a second core, bit for bit.

E1's actor and critic are separate MLPs; their only meeting points in an update are the loss (a sum, so
each network's gradients come from its own term alone) and the global gradient-norm clip (the norm of
the per-tensor norms, in parameter order).  :class:`CriticLearner` holds the critic MLP and value head
with their own optimiser and does the critic's share of a minibatch: the clipped value loss, its
backward pass, the per-tensor gradient norms, and the clipped Adam step once it has the actor's norms
too: each half combines every norm into the same clip coefficient (:func:`combined_coefficient`), so the
halves exchange norms once per minibatch and neither waits for the other's arithmetic.
:class:`CriticHost` drives it through an update's minibatches.  The actor's share (:class:`LearnerHalf`
over the actor's parameters) stays in :func:`~autorobotist.evaluation.protocols.ppo.update`
(:class:`~autorobotist.evaluation.protocols.ppo.SplitCritic`).

Splitting changes no bit: the gradient of ``vf · value_loss + action_loss − ent · entropy`` with respect
to a critic parameter is the gradient of ``vf · value_loss`` alone (the sum's backward passes 1 to each
term), the per-tensor norms are per tensor, the total norm stacks them in the original order, and
Adam and the clip's scaling are elementwise (tested against the one-backward update).

With several cores and a long run, the first env helper (:mod:`.ppo_envs`, :class:`~.ppo_envs.RemoteCritic`)
hosts a :class:`CriticHost` and does its half of every minibatch while the learner does the other half;
after each update its weights come back for the rollout's values.  On one core the learner keeps the
one-backward update (one :class:`LearnerHalf` over every parameter).
"""

from __future__ import annotations

from typing import Any

import numpy as np

CRITIC_PARAMS = ("critic.", "value_head.")
"""Name prefixes of the critic's parameters in the actor-critic module."""


def split_names(names: list[str]) -> tuple[list[int], list[int]]:
    """Positions of the actor's and of the critic's parameters in ``names`` (``named_parameters`` order)."""
    critic = [i for i, n in enumerate(names) if n.startswith(CRITIC_PARAMS)]
    return [i for i, n in enumerate(names) if not n.startswith(CRITIC_PARAMS)], critic


def clipped_value_loss(values: Any, old_values: Any, returns: Any, clip_range: float, clip: bool) -> Any:
    """IK ppo.py's value loss of a minibatch (``(b,)`` tensors): ``0.5 · max`` of the squared errors of the
    values and of the values clipped to ±``clip_range`` around the rollout's, mean (``clip``), else
    ``0.5 · mean squared error``."""
    import torch

    if clip:
        v_clipped = old_values + (values - old_values).clamp(-clip_range, clip_range)
        return 0.5 * torch.max((values - returns).pow(2), (v_clipped - returns).pow(2)).mean()
    return 0.5 * (returns - values).pow(2).mean()


def clip_coefficient(norms: list[Any], max_norm: float) -> Any:
    """``clip_grad_norm_``'s coefficient from the per-tensor gradient norms in parameter order: the norm
    of their stack, ``max_norm / (total + 1e-6)`` clamped at 1 (a 0-d float32 tensor)."""
    import torch

    total_norm = torch.linalg.vector_norm(torch.stack(norms), 2.0)
    return torch.clamp(float(max_norm) / (total_norm + 1e-6), max=1.0)


class LearnerHalf:
    """One network's parameters with their optimiser: gradients → per-tensor norms → clipped Adam step.

    ``flat``: :class:`~.ppo_optim.FlatAdam` over the parameters (the caller has checked it matches torch's
    Adam here), else ``torch.optim.Adam`` and per-tensor scaling, as ``clip_grad_norm_`` scales."""

    def __init__(self, params: list[Any], lr: float, eps: float, flat: bool) -> None:
        import torch

        from autorobotist.evaluation.protocols.ppo_optim import FlatAdam

        self.params = params
        self.flat = flat
        self.optimizer: Any = FlatAdam(params, lr=lr, eps=eps) if flat else torch.optim.Adam(params, lr=lr, eps=eps)

    def set_lr(self, lr: float) -> None:
        if self.flat:
            self.optimizer.lr = lr
        else:
            for group in self.optimizer.param_groups:
                group["lr"] = lr

    def zero_grad(self) -> None:
        self.optimizer.zero_grad()  # FlatAdam and torch's Adam both set the gradients to None

    def grad_norms(self) -> list[Any]:
        """The per-tensor 2-norms of the gradients (0-d float32 tensors, parameter order)."""
        import torch

        with torch.no_grad():
            grads = self.optimizer.gather_grads() if self.flat else [p.grad for p in self.params]
            return list(torch._foreach_norm(grads, 2.0))

    def clipped_step(self, coef: Any) -> None:
        """Scale the gradients by the clip coefficient ``coef`` (0-d tensor), then one Adam step."""
        import torch

        with torch.no_grad():
            if self.flat:
                self.optimizer.grad.mul_(coef)
            else:
                torch._foreach_mul_([p.grad for p in self.params], coef)
        self.optimizer.step()


class CriticLearner:
    """V(x) and the clipped value loss's updates for one training run; the critic's weights come from the
    learner's initialisation (``state``: ``critic.*`` and ``value_head.*`` arrays by parameter name)."""

    def __init__(self, state: dict[str, np.ndarray], n_hidden: int, lr: float, eps: float, flat: bool,
                 clip_range: float, clip_value_loss: bool, vf_coef: float) -> None:
        import torch

        self.layers = [(torch.tensor(state[f"critic.{2 * i}.weight"]).requires_grad_(),
                        torch.tensor(state[f"critic.{2 * i}.bias"]).requires_grad_()) for i in range(n_hidden)]
        self.head = (torch.tensor(state["value_head.weight"]).requires_grad_(),
                     torch.tensor(state["value_head.bias"]).requires_grad_())
        params = [p for wb in self.layers for p in wb] + list(self.head)
        self.half = LearnerHalf(params, lr, eps, flat)
        self.clip_range, self.clip_value_loss, self.vf_coef = clip_range, clip_value_loss, vf_coef

    def values(self, x: Any) -> Any:
        """V(x) for rows ``x`` ``(m, obs_dim)`` float32: ``(m,)`` (with autograd wherever it is on)."""
        from torch.nn import functional as F

        h = x
        for w, b in self.layers:
            h = F.linear(h, w, b).tanh()
        return F.linear(h, *self.head).squeeze(-1)

    def minibatch_norms(self, x: Any, old_values: Any, returns: Any) -> list[Any]:
        """The value loss (IK ppo.py: clipped around the rollout's values, 0.5 · max of squares, × vf_coef)
        of one minibatch (``x`` ``(b, obs_dim)``, ``old_values`` and ``returns`` ``(b,)``), its backward
        pass, and its gradients' per-tensor norms."""

        value_loss = clipped_value_loss(self.values(x), old_values, returns, self.clip_range, self.clip_value_loss)
        self.half.zero_grad()
        (value_loss * self.vf_coef).backward()
        return self.half.grad_norms()


def combined_coefficient(actor_norms: list[Any], critic_norms: list[Any], gather: list[int], max_norm: float) -> Any:
    """:func:`clip_coefficient` over both halves' per-tensor gradient norms, ``gather[i]`` being parameter
    ``i``'s index in ``[*actor_norms, *critic_norms]``.  Each half computes it from the same values (the
    other half's norms travel as their float32 bytes), so both get the same bits."""
    norms = [*actor_norms, *critic_norms]
    return clip_coefficient([norms[g] for g in gather], max_norm)


class CriticHost:
    """A :class:`CriticLearner` driven update by update: the critic half of
    :func:`~autorobotist.evaluation.protocols.ppo.update`'s minibatches, hosted by an env helper.
    ``gather`` and ``max_norm``: :func:`combined_coefficient`'s, for the clipped step."""

    def __init__(self, learner: CriticLearner, batch_size: int, gather: list[int], max_norm: float) -> None:
        self.learner, self.batch_size = learner, batch_size
        self.gather, self.max_norm = list(gather), float(max_norm)
        self._batches: list[Any] = []
        self._b: tuple[Any, Any, Any] | None = None
        self._norms: list[Any] = []

    def begin_update(self, lr: float, obs: Any, old_values: Any, returns: Any, perms: list[Any]) -> None:
        """An update: learning rate; the rollout's normalised observations ``(N, obs_dim)``, values ``(N,)``
        and GAE returns ``(N,)`` (float32, ``N = n_steps · n_envs``); one index permutation ``(N,)`` per
        epoch.  Its minibatches follow in order."""
        self.learner.half.set_lr(lr)
        self._b = (obs, old_values, returns)
        bs = self.batch_size
        self._batches = [perm[k * bs:(k + 1) * bs] for perm in perms for k in range(perm.shape[0] // bs)]
        self._batches.reverse()

    @property
    def minibatches_left(self) -> int:
        return len(self._batches)

    def minibatch_norms(self) -> list[Any]:
        """The next minibatch's value-loss backward pass: its per-tensor gradient norms."""
        assert self._b is not None and self._batches, "minibatch_norms() outside an update"
        idx = self._batches.pop()
        b_obs, b_val, b_ret = self._b
        self._norms = self.learner.minibatch_norms(b_obs[idx], b_val[idx], b_ret[idx])
        return self._norms

    def clipped_step(self, actor_norms: list[Any]) -> None:
        """The clip coefficient from the actor's per-tensor norms of this minibatch and the critic's
        (:func:`combined_coefficient`, as the learner computes it), then the critic's scaled Adam step."""
        import torch

        with torch.no_grad():
            coef = combined_coefficient(actor_norms, self._norms, self.gather, self.max_norm)
        self.learner.half.clipped_step(coef)

    def weights(self) -> np.ndarray:
        """Every critic parameter (layers, then the value head; weight before bias), flattened: float32."""
        return np.concatenate([p.detach().numpy().reshape(-1) for p in self.learner.half.params])


__all__ = ["CriticHost", "CriticLearner", "LearnerHalf", "clip_coefficient", "clipped_value_loss",
           "combined_coefficient", "split_names"]
