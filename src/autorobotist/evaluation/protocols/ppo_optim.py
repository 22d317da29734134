"""PPO's optimiser step over one flat parameter buffer, bit for bit torch's (:class:`FlatAdam`).

torch's ``Adam`` (single-tensor path, the CPU default) runs about eight small kernels per parameter
tensor per step; for PPO's ten tensors of a few thousand floats that is dispatch cost, not arithmetic.
:class:`FlatAdam` runs the same arithmetic once over one buffer holding every parameter; its gradient
copy is where ``clip_grad_norm_``'s coefficient scales the gradients
(:class:`~.ppo_critic.LearnerHalf`).  Whether the CPU kernels round a long
buffer as they round each small tensor is a property of the machine's vector code, so
:meth:`FlatAdam.matches_torch` checks it on the run's parameter shapes before training uses it.
"""

from __future__ import annotations

from typing import Any


class FlatAdam:
    """``torch.optim.Adam`` (no weight decay, no amsgrad) over one flat buffer holding every parameter.

    The parameters become views into ``self.flat`` (each segment starting on a 16-float boundary);
    :meth:`step` runs torch's single-tensor Adam arithmetic (``lerp_``, ``mul_``/``addcmul_``, the
    bias corrections in Python floats, ``sqrt``/``div``/``add_``, ``addcdiv_``) once on the buffer
    instead of once per parameter.  Elementwise, that is the same arithmetic; whether the CPU kernels'
    vector and scalar paths round alike is checked by :meth:`matches_torch` before it is used.
    Gradients are gathered into ``self.grad`` (:meth:`gather_grads`), where clipping scales them.
    """

    ALIGN = 16

    def __init__(self, params: list[Any], lr: float, eps: float, betas: tuple[float, float] = (0.9, 0.999)):
        import torch

        self.params = params
        self.lr, self.eps, (self.beta1, self.beta2) = float(lr), float(eps), betas
        self.offsets: list[int] = []
        total = 0
        for p in params:
            self.offsets.append(total)
            total += -(-p.numel() // self.ALIGN) * self.ALIGN
        self.flat = torch.zeros(total)
        self.grad = torch.zeros(total)
        for p, off in zip(params, self.offsets, strict=True):
            self.flat[off:off + p.numel()].copy_(p.detach().reshape(-1))
            p.data = self.flat[off:off + p.numel()].view(p.shape)
        self._grad_views = [self.grad[off:off + p.numel()].view(p.shape)
                            for p, off in zip(params, self.offsets, strict=True)]
        self.exp_avg = torch.zeros(total)
        self.exp_avg_sq = torch.zeros(total)
        self.steps = 0

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    def gather_grads(self) -> list[Any]:
        """Copy every parameter's gradient into its segment of ``self.grad``; returns the segment views."""
        for p, view in zip(self.params, self._grad_views, strict=True):
            view.copy_(p.grad)
        return self._grad_views

    def step(self) -> None:
        import torch

        with torch.no_grad():
            self.steps += 1
            step = float(self.steps)
            self.exp_avg.lerp_(self.grad, 1 - self.beta1)
            self.exp_avg_sq.mul_(self.beta2).addcmul_(self.grad, self.grad, value=1 - self.beta2)
            bias_correction1 = 1 - self.beta1 ** step
            bias_correction2 = 1 - self.beta2 ** step
            step_size = self.lr / bias_correction1
            bias_correction2_sqrt = bias_correction2 ** 0.5
            denom = (self.exp_avg_sq.sqrt() / bias_correction2_sqrt).add_(self.eps)
            self.flat.addcdiv_(self.exp_avg, denom, value=-step_size)

    @staticmethod
    def matches_torch(shapes: list[tuple[int, ...]], lr: float, eps: float, steps: int = 3, seed: int = 0) -> bool:
        """Whether :class:`FlatAdam` gives torch Adam's parameters bit for bit on this machine, for
        parameters of these shapes and random gradients (including tiny, huge and zero entries)."""
        import torch

        gen = torch.Generator().manual_seed(seed)
        ref = [torch.randn(s, generator=gen).requires_grad_() for s in shapes]
        mine = [p.detach().clone().requires_grad_() for p in ref]
        opt_ref = torch.optim.Adam(ref, lr=lr, eps=eps)
        opt_flat = FlatAdam(mine, lr=lr, eps=eps)
        for k in range(steps):
            scale = (1e-30, 1.0, 1e3)[k % 3]
            for a, b in zip(ref, mine, strict=True):
                g = torch.randn(a.shape, generator=gen) * scale
                g[torch.rand(a.shape, generator=gen) < 0.1] = 0.0
                a.grad, b.grad = g.clone(), g.clone()
            opt_ref.step()
            opt_flat.gather_grads()
            opt_flat.step()
        return all(torch.equal(a.detach(), b.detach()) and
                   a.detach().numpy().tobytes() == b.detach().numpy().tobytes() for a, b in zip(ref, mine, strict=True))


__all__ = ["FlatAdam"]
