"""The PPO loop's normaliser: numpy's bits from the patched extension's kernels, and numpy wherever they
are missing or differ."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from autorobotist.design.samples import sample
from autorobotist.evaluation.protocols import ppo, ppo_normalize
from autorobotist.evaluation.protocols.ppo import Clock, PPOConfig, ShortPPOConfig, train
from autorobotist.evaluation.protocols.ppo_normalize import (
    NATIVE_VERSION,
    Normalizer,
    native_kernels,
    native_matches,
)
from autorobotist.evaluation.protocols.ppo_reference import train_reference

cpp = pytest.importorskip("evogym.simulator_cpp")
if getattr(cpp, "AUTOROBOTIST_NORMALIZE", 0) != NATIVE_VERSION:
    pytest.skip("the installed simulator extension has no normalisation kernels (scripts/setup.sh)",
                allow_module_level=True)


@pytest.mark.parametrize(("n_envs", "obs_dim"), [(4, 20), (4, 58), (4, 333), (1, 7), (2, 130), (3, 9)])
def test_the_kernels_give_numpys_bits_here(n_envs, obs_dim):
    """On this machine the kernels give the numpy normaliser's outputs and statistics bit for bit (the
    paper's 4 envs and other counts below numpy's pairwise-sum block); else numpy is what runs."""
    assert native_matches(cpp, n_envs, obs_dim, PPOConfig(), steps=96, seed=n_envs)
    assert native_kernels(n_envs, obs_dim, PPOConfig()) is cpp


def test_the_self_check_can_fail():
    """The self-check compares real results: kernels with a reward clip 1e-6 off (some float32 ulps)
    differ from numpy."""
    wrong = types.SimpleNamespace(ObsNormalizer=cpp.ObsNormalizer, reward_normalize=lambda *a: cpp.reward_normalize(
        *a[:8], a[8] * (1 - 1e-6), a[9]))
    cfg = PPOConfig(clip_reward=1e-3)  # small enough that the clip is reached
    assert native_matches(cpp, 4, 20, cfg)
    assert not native_matches(wrong, 4, 20, cfg)


def test_an_extension_without_the_kernels_gets_numpy(monkeypatch):
    """The stock extension or an older wheel: no kernels, numpy."""
    import evogym

    fake = types.ModuleType("evogym.simulator_cpp")
    monkeypatch.setitem(sys.modules, "evogym.simulator_cpp", fake)
    monkeypatch.setattr(evogym, "simulator_cpp", fake)
    assert native_kernels(4, 20, PPOConfig()) is None


def test_observations_of_another_dtype_take_numpys_path():
    """float32 observations: numpy reduces them in float32, so the kernel (float64) is not used for them."""
    cfg = PPOConfig()
    ref, mine = Normalizer(6, 4, cfg), Normalizer(6, 4, cfg, cpp)
    rng = np.random.default_rng(3)
    out = np.empty((4, 6), np.float32)
    for _ in range(5):
        obs = (rng.standard_normal((4, 6)) * 1e3).astype(np.float32)
        mine.observations_into(obs, out, update=True)
        assert out.tobytes() == ref.observations(obs, update=True).astype(np.float32).tobytes()


def test_bad_shapes_are_one_clear_error():
    kernel = cpp.ObsNormalizer()
    with pytest.raises(ValueError, match="mean and var must be"):
        kernel.step(np.zeros((4, 3)), np.zeros(2), np.ones(3), 1e-4, True, 1e-8, 10.0, np.empty((4, 3), np.float32))
    with pytest.raises(ValueError, match="out must be"):
        kernel.step(np.zeros((4, 3)), np.zeros(3), np.ones(3), 1e-4, True, 1e-8, 10.0, np.empty((3, 3), np.float32))
    with pytest.raises(ValueError, match="done and ret must be"):
        cpp.reward_normalize(np.zeros(4), np.zeros(3, bool), np.zeros(4), np.zeros(()), np.ones(()), 1e-4,
                             0.99, 1e-8, 10.0, np.empty(4, np.float32))
    with pytest.raises(TypeError):  # an array the kernel would have to copy is refused, not written to a copy
        kernel.step(np.zeros((4, 3)), np.zeros(3, np.float32), np.ones(3), 1e-4, True, 1e-8, 10.0,
                    np.empty((4, 3), np.float32))


def test_the_training_loop_with_the_kernels_and_without_is_the_reference(monkeypatch):
    """The fast loop uses the kernels (checked) and gives the reference loop's curve and policy bytes;
    with numpy instead (no kernels) the same."""
    cfg = ShortPPOConfig(total_timesteps=512 * 4, eval_interval=2)
    used = []
    real = ppo.native_kernels

    def spy(*a):
        used.append(real(*a))
        return used[-1]

    monkeypatch.setattr(ppo, "native_kernels", spy)
    body = sample("biped")
    ref = train_reference(cfg, body, "Walker-v0", 5, 4, Clock(), Clock())
    fast = train(cfg, body, "Walker-v0", 5, 4, Clock(), Clock())
    assert used == [cpp]
    assert fast.curve == ref.curve and fast.policy == ref.policy
    monkeypatch.setattr(ppo, "native_kernels", lambda *a: None)
    numpy_only = train(cfg, body, "Walker-v0", 5, 4, Clock(), Clock())
    assert numpy_only.curve == ref.curve and numpy_only.policy == ref.policy
    assert ppo_normalize.Normalizer is ppo.Normalizer
