"""FusedEnv reproduces each task's gymnasium env bit for bit (observation, reward, end flags), with
its C++ half (the patched simulator's FusedStepper) and with its numpy pieces alone."""

from __future__ import annotations

import numpy as np
import pytest

from autorobotist.design import sample_body
from autorobotist.evaluation.protocols.ppo import ActionOffset
from autorobotist.tasks import fused as fused_module
from autorobotist.tasks.envs import make_env
from autorobotist.tasks.fused import STEP_VAR, FusedEnv, mean_rows
from autorobotist.tasks.registry import TASKS


def _has_native_half() -> bool:
    import evogym.simulator_cpp as cpp

    return hasattr(cpp, "FusedStepper")


NATIVE = {(task, size) for task in TASKS for size in (5, 10)}
"""Where the C++ half serves: every task at both sizes (the 10×10 Balancer's shifted reward through
its shifted centres, fused.SHIFTED_REWARDS)."""


def _bits(x) -> bytes:
    return np.asarray(x, dtype=np.float64).tobytes()


def _compare(task: str, size: int, body, steps: int, seed: int = 0) -> tuple[int, bool, bool]:
    ref = ActionOffset(make_env(task, size, body), 1.0)
    fused = FusedEnv(make_env(task, size, body), task, 1.0)
    o_ref, _ = ref.reset(seed=seed)
    assert _bits(o_ref) == _bits(fused.reset(seed=seed))
    rng = np.random.default_rng([seed, size])
    episodes = 0
    for k in range(steps):
        a = rng.normal(0.0, 0.6, ref.action_space.shape)  # beyond the bounds too: the clip matters
        o1, r1, te1, tr1, _ = ref.step(a)
        o2, r2, te2, tr2 = fused.step(a)
        assert _bits(o1) == _bits(o2), f"{task} {size}: observation differs at step {k}"
        assert _bits(r1) == _bits(r2), f"{task} {size}: reward differs at step {k}: {r1!r} vs {r2!r}"
        assert (bool(te1), bool(tr1)) == (te2, tr2), f"{task} {size}: end flags differ at step {k}"
        if te1 or tr1:
            episodes += 1
            o_ref, _ = ref.reset()
            assert _bits(o_ref) == _bits(fused.reset())
    fused_used, native_used = fused.fused, fused.native
    ref.close()
    fused.close()
    return episodes, fused_used, native_used


@pytest.mark.parametrize("half", ["native", "python"])
@pytest.mark.parametrize("size", [5, 10])
@pytest.mark.parametrize("task", list(TASKS))
def test_fused_step_is_the_gymnasium_step_bit_for_bit(task, size, half, monkeypatch):
    """Recorded random actions (beyond the bounds too); for two cases past the time limit, so a reset
    is compared too (the time limit and reset are the same code for every task)."""
    monkeypatch.setenv(STEP_VAR, half)
    body = sample_body(size, np.random.default_rng([7, size, list(TASKS).index(task)]))
    whole = (task, size) in {("Walker-v0", 5), ("Climber-v0", 10), ("Carrier-v0", 5), ("Jumper-v0", 5)}
    episodes, fused_used, native_used = _compare(task, size, body,
                                                 steps=TASKS[task].episode_steps + 20 if whole else 200)
    assert fused_used, "every registered task has a StepSpec matching its upstream step"
    assert episodes >= 1 or not whole
    expect_native = half == "native" and (task, size) in NATIVE and _has_native_half()
    assert native_used == expect_native


@pytest.mark.skipif(not _has_native_half(), reason="the installed simulator has no C++ fused step")
def test_the_patched_simulator_serves_the_native_half_on_the_study_tasks():
    """scripts/setup.sh installs the C++ half: the tasks that pay for most training use it."""
    for task in ("Walker-v0", "Carrier-v0", "Pusher-v0"):
        env = FusedEnv(make_env(task, 5, sample_body(5, np.random.default_rng(1))), task, 1.0)
        assert env.native, task
        env.close()


@pytest.mark.parametrize("half", ["native", "python"])
def test_a_wrong_action_length_is_one_clear_error(half, monkeypatch):
    monkeypatch.setenv(STEP_VAR, half)
    body = sample_body(5, np.random.default_rng(2))
    env = FusedEnv(make_env("Walker-v0", 5, body), "Walker-v0", 1.0)
    env.reset(seed=0)
    n = env.low.shape[0]
    with pytest.raises(ValueError, match=f"expected action with {n} values but got {n + 1}"):
        env.step(np.zeros(n + 1))
    env.close()


def test_an_unknown_half_is_refused_by_name(monkeypatch):
    monkeypatch.setenv(STEP_VAR, "fortran")
    with pytest.raises(ValueError, match="AUTOROBOTIST_FUSED_STEP must be one of native, python, got 'fortran'"):
        fused_module.step_choice()


def test_an_env_whose_step_differs_from_its_spec_uses_its_own_step(monkeypatch):
    """A class resolving ``step`` elsewhere (a changed upstream) is not fused, and still matches."""
    from evogym.envs.walk import WalkingFlat

    class Patched(WalkingFlat):
        def step(self, action):  # same behaviour, another function
            return super().step(action)

    body = sample_body(5, np.random.default_rng(3))
    env = make_env("Walker-v0", 5, body)
    env.unwrapped.__class__ = Patched
    fused = FusedEnv(env, "Walker-v0", 1.0)
    assert not fused.fused
    ref = ActionOffset(make_env("Walker-v0", 5, body), 1.0)
    ref.reset(seed=0)
    fused.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.normal(0.0, 0.5, ref.action_space.shape)
        o1, r1, *_ = ref.step(a)
        o2, r2, *_ = fused.step(a)
        assert _bits(o1) == _bits(o2) and _bits(r1) == _bits(r2)


def test_mean_rows_is_numpys_mean_bit_for_bit():
    rng = np.random.default_rng(0)
    for n in (1, 7, 36, 121, 400):
        x = np.asfortranarray(rng.normal(0, 10, (2, n)))
        assert mean_rows(x).tobytes() == np.mean(x, axis=1).tobytes()
        c = np.ascontiguousarray(x)
        assert mean_rows(c).tobytes() == np.mean(c, axis=1).tobytes()


@pytest.mark.skipif(not _has_native_half(), reason="the installed simulator has no C++ fused step")
def test_a_wheel_without_the_reward_shift_keeps_the_shifted_reward_in_numpy(monkeypatch):
    """An extension older than the reward shift (a wheel built before it) is not used for the 10×10
    Balancer, whose numpy pieces then give the gymnasium step; the other tasks keep their C++ half."""
    import evogym.simulator_cpp as cpp

    monkeypatch.setattr(cpp, "AUTOROBOTIST_FUSED_STEP", fused_module.NATIVE_SHIFT_VERSION - 1)
    body = sample_body(10, np.random.default_rng(4))
    env = FusedEnv(make_env("Balancer-v0", 10, body), "Balancer-v0", 1.0)
    assert env.fused and not env.native
    env.close()
    env = FusedEnv(make_env("Walker-v0", 10, body), "Walker-v0", 1.0)
    assert env.native
    env.close()
    _, fused_used, native_used = _compare("Balancer-v0", 10, body, steps=60)
    assert fused_used and not native_used


@pytest.mark.skipif(not _has_native_half(), reason="the installed simulator has no C++ fused step")
def test_a_reward_shift_of_the_wrong_length_is_one_clear_error():
    import evogym.simulator_cpp as cpp

    body = sample_body(5, np.random.default_rng(5))
    env = FusedEnv(make_env("Balancer-v0", 5, body), "Balancer-v0", 1.0)
    with pytest.raises(ValueError, match="the reward shift has 2 values"):
        cpp.FusedStepper(env.sim, [2, 3], env._indices.astype(np.float64), env.low, env.high, 1.0, 0.1, 0.1, 0,
                         [0.0, 0.2, 0.3])
    env.close()
