"""The PPO loop's observation and reward normalisation (sb3 ``VecNormalize``, as E1 wrapped its
training envs): the running statistics (:class:`RunningMeanStd`) and the normaliser over the
training envs (:class:`Normalizer`).

Two ways to run one step, the same bits: numpy (:meth:`Normalizer.observations`,
:meth:`Normalizer.rewards`, the reference loop's) and, in the training loop, :meth:`Normalizer.
observations_into` / :meth:`Normalizer.rewards_into`, which write the float32 rollout rows in one
call of the patched simulator extension's kernels (``scripts/evogym_patch/Normalize.cpp``: the same
IEEE operations in numpy's order) where :func:`native_kernels` finds them and they give numpy's bits
on this run's shapes; numpy otherwise.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from autorobotist.evaluation.protocols.ppo_policy import OBS_EPS, clip_floats, normalize_obs

NATIVE_VERSION = 1
"""``evogym.simulator_cpp.AUTOROBOTIST_NORMALIZE`` that :func:`native_kernels` uses."""


def mean_var(batch: np.ndarray) -> tuple[Any, Any]:
    """``(np.mean(batch, axis=0), np.var(batch, axis=0))`` bit for bit: numpy's own steps (``add.reduce``,
    a true divide by the count; the squared deviations from that mean reduced and divided again)
    without its Python layers.  ``batch`` ``(n, *shape)`` float64."""
    n = batch.shape[0]
    mean = np.add.reduce(batch, 0) / n
    x = batch - mean
    np.square(x, out=x)
    return mean, np.add.reduce(x, 0) / n


class RunningMeanStd:
    """Parallel running mean / variance (sb3 semantics: mean 0, var 1, count 1e-4 at the start)."""

    def __init__(self, shape: tuple[int, ...] = ()):
        self.mean = np.zeros(shape, np.float64)
        self.var = np.ones(shape, np.float64)
        self.count = 1e-4

    def update(self, batch: np.ndarray) -> None:
        """Fold in ``batch`` of shape ``(n, *shape)``."""
        b_mean, b_var = mean_var(batch)
        b_count = batch.shape[0]
        delta = b_mean - self.mean
        tot = self.count + b_count
        self.mean = self.mean + delta * b_count / tot
        m2 = self.var * self.count + b_var * b_count + np.square(delta) * self.count * b_count / tot
        self.var = m2 / tot
        self.count = b_count + self.count


class Normalizer:
    """sb3 ``VecNormalize`` over ``n_envs`` envs: observations (running statistics, clip) and rewards
    (divided by the std of the running discounted return, clip).

    ``cfg`` needs ``normalize_observations``, ``normalize_rewards``, ``clip_obs``, ``clip_reward`` and
    ``gamma`` (a :class:`~.ppo.PPOConfig`).  ``kernels``: the extension module of
    :func:`native_kernels`, which the ``*_into`` methods then call (their statistics stay arrays,
    updated in place); None: numpy.
    """

    EPS = OBS_EPS

    def __init__(self, obs_dim: int, n_envs: int, cfg: Any, kernels: Any = None):
        self.cfg = cfg
        self.obs_rms = RunningMeanStd((obs_dim,))
        self.ret_rms = RunningMeanStd(())
        self.ret = np.zeros(n_envs, np.float64)
        self.kernels = kernels
        self._obs_kernel = None if kernels is None else kernels.ObsNormalizer()
        self._clip_obs, self._clip_reward = float(cfg.clip_obs), float(cfg.clip_reward)
        self._gamma = float(cfg.gamma)

    def observations(self, obs: np.ndarray, update: bool) -> np.ndarray:
        """``obs`` ``(n_envs, obs_dim)`` float64 → normalised (updating the statistics first if asked)."""
        if not self.cfg.normalize_observations:
            return obs
        if update:
            self.obs_rms.update(obs)
        return normalize_obs(obs, self.obs_rms.mean, self.obs_rms.var, self.cfg.clip_obs)

    def rewards(self, rewards: np.ndarray, dones: np.ndarray) -> np.ndarray:
        """Raw rewards ``(n_envs,)`` → training rewards; the running return restarts where ``dones``."""
        if not self.cfg.normalize_rewards:
            return rewards
        self.ret = self.ret * self.cfg.gamma + rewards
        self.ret_rms.update(self.ret)
        out = clip_floats(rewards / np.sqrt(self.ret_rms.var + self.EPS), -self.cfg.clip_reward, self.cfg.clip_reward)
        self.ret[dones] = 0.0
        return out

    def observations_into(self, obs: np.ndarray, out: np.ndarray, update: bool) -> None:
        """:meth:`observations` of ``obs`` ``(n_envs, obs_dim)`` float64 written into ``out`` (the same
        shape, float32, C-contiguous: a rollout row).  Observations of another dtype take numpy's path
        (numpy reduces them in their own precision)."""
        if self._obs_kernel is None or not self.cfg.normalize_observations or obs.dtype != np.float64:
            out[...] = self.observations(obs, update)
            return
        obs = np.ascontiguousarray(obs)
        rms = self.obs_rms
        rms.count = self._obs_kernel.step(obs, rms.mean, rms.var, rms.count, update, self.EPS, self._clip_obs, out)

    def rewards_into(self, rewards: np.ndarray, dones: np.ndarray, out: np.ndarray) -> None:
        """:meth:`rewards` of ``rewards`` ``(n_envs,)`` float64 and ``dones`` ``(n_envs,)`` bool written into
        ``out`` (``(n_envs,)`` float32, C-contiguous)."""
        if self.kernels is None or not self.cfg.normalize_rewards:
            out[...] = self.rewards(rewards, dones)
            return
        rms = self.ret_rms  # numpy promotes float32 rewards to float64 exactly at every operation: convert first
        rewards, dones = np.ascontiguousarray(rewards, np.float64), np.ascontiguousarray(dones, np.bool_)
        rms.count = self.kernels.reward_normalize(rewards, dones, self.ret, rms.mean, rms.var, rms.count,
                                                  self._gamma, self.EPS, self._clip_reward, out)

    def state(self) -> tuple[np.ndarray, ...]:
        """Every statistic as float64 arrays: obs mean ``(obs_dim,)``, var, count ``()``; the return's
        mean, var, count ``()``; the running returns ``(n_envs,)``."""
        o, r = self.obs_rms, self.ret_rms
        return tuple(np.asarray(v, np.float64) for v in (o.mean, o.var, o.count, r.mean, r.var, r.count, self.ret))


def native_kernels(n_envs: int, obs_dim: int, cfg: Any) -> Any:
    """The patched simulator extension's normalisation kernels if it has them (version
    :data:`NATIVE_VERSION`) and they give numpy's bits for ``n_envs`` × ``obs_dim`` and ``cfg``'s
    constants on this machine (:func:`native_matches`); None otherwise (stock simulator, an older wheel,
    a mismatch)."""
    try:
        import evogym.simulator_cpp as cpp  # the stock extension has no kernels
    except ImportError:
        return None
    if getattr(cpp, "AUTOROBOTIST_NORMALIZE", 0) != NATIVE_VERSION:
        return None
    key = (int(n_envs), int(obs_dim), float(cfg.gamma), float(cfg.clip_obs), float(cfg.clip_reward))
    return cpp if _matches(cpp, *key) else None


def native_matches(kernels: Any, n_envs: int, obs_dim: int, cfg: Any, steps: int = 48, seed: int = 0) -> bool:
    """Whether ``kernels`` give :class:`Normalizer`'s numpy bits, outputs and every statistic, over
    ``steps`` steps of random observations and rewards of these shapes: wide scales (1e-12 to 1e12),
    signed zeros, a constant column, values beyond the clips, episode ends."""
    rng = np.random.default_rng(seed)
    cfg = _Constants(float(cfg.gamma), float(cfg.clip_obs), float(cfg.clip_reward))
    ref, mine = Normalizer(obs_dim, n_envs, cfg), Normalizer(obs_dim, n_envs, cfg, kernels)
    got_o, got_r = np.empty((n_envs, obs_dim), np.float32), np.empty(n_envs, np.float32)
    for k in range(steps):
        scale = 10.0 ** rng.integers(-12, 13, (n_envs, obs_dim))
        obs = rng.standard_normal((n_envs, obs_dim)) * scale
        obs[:, 0] = 0.25  # a constant column (its variance decays to 0)
        if k % 5 == 0:
            obs[rng.random((n_envs, obs_dim)) < 0.3] = -0.0
        rew = rng.standard_normal(n_envs) * 10.0 ** rng.integers(-6, 4, n_envs)
        if k % 7 == 3:
            rew[0] = -0.0
        dones = rng.random(n_envs) < 0.2
        update = k % 4 != 3
        want_o = ref.observations(obs, update).astype(np.float32)
        want_r = ref.rewards(rew, dones).astype(np.float32)
        mine.observations_into(obs, got_o, update)
        mine.rewards_into(rew, dones, got_r)
        if want_o.tobytes() != got_o.tobytes() or want_r.tobytes() != got_r.tobytes():
            return False
        if any(a.tobytes() != b.tobytes() for a, b in zip(ref.state(), mine.state(), strict=True)):
            return False
    return True


class _Constants:
    """The config fields a :class:`Normalizer` reads, both normalisations on (the self-check's)."""

    normalize_observations = normalize_rewards = True

    def __init__(self, gamma: float, clip_obs: float, clip_reward: float):
        self.gamma, self.clip_obs, self.clip_reward = gamma, clip_obs, clip_reward


@functools.lru_cache(maxsize=64)
def _matches(kernels: Any, n_envs: int, obs_dim: int, gamma: float, clip_obs: float, clip_reward: float) -> bool:
    return native_matches(kernels, n_envs, obs_dim, _Constants(gamma, clip_obs, clip_reward))


__all__ = ["NATIVE_VERSION", "Normalizer", "RunningMeanStd", "mean_var", "native_kernels", "native_matches"]
