"""The fast PPO loop (``ppo.train``) is the reference loop (``ppo_reference.train_reference``) bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from autorobotist.design import sample_body
from autorobotist.design.samples import sample
from autorobotist.evaluation.protocols import ppo
from autorobotist.evaluation.protocols.ppo import Clock, FlatAdam, ShortPPOConfig, train
from autorobotist.evaluation.protocols.ppo_reference import train_reference

from .helper_spawns import count_spawns

CFG = ShortPPOConfig(total_timesteps=512 * 4, eval_interval=2)  # 5 updates, evaluations after 2 and 4


def _both(body, task: str, size: int, seed: int = 0):
    a = train_reference(CFG, body, task, size, seed, Clock(), Clock())
    b = train(CFG, body, task, size, seed, Clock(), Clock())
    return a, b


@pytest.mark.parametrize(("task", "size", "body_name"), [
    ("Walker-v0", 5, "biped"),
    ("Walker-v0", 5, "random"),
    ("Carrier-v0", 5, "random"),
    ("Pusher-v0", 5, "random"),
    ("Jumper-v0", 10, "random"),
])
def test_fast_loop_gives_the_reference_curve_and_policy_bytes(task, size, body_name):
    body = sample("biped") if body_name == "biped" else sample_body(size, np.random.default_rng([11, size]))
    ref, fast = _both(body, task, size, seed=3)
    assert len(ref.curve) >= 1
    assert fast.curve == ref.curve  # floats compared exactly
    assert fast.policy == ref.policy  # the saved actor weights and observation statistics, byte for byte
    assert (fast.env_steps, fast.eval_env_steps) == (ref.env_steps, ref.eval_env_steps)


@pytest.mark.parametrize("schedule", ["linear-to-zero", "constant"])
def test_every_learning_rate_schedule_gives_the_reference_result(schedule):
    """``paper-decay``'s schedule (and the constant rate) reach Adam the same way in both loops."""
    cfg = ShortPPOConfig(total_timesteps=512 * 4, eval_interval=2, lr_schedule=schedule)
    body = sample("biped")
    ref = train_reference(cfg, body, "Walker-v0", 5, 2, Clock(), Clock())
    fast = train(cfg, body, "Walker-v0", 5, 2, Clock(), Clock())
    assert fast.curve == ref.curve and fast.policy == ref.policy
    default = train(CFG, body, "Walker-v0", 5, 2, Clock(), Clock())
    assert fast.policy != default.policy  # the schedule reached the optimiser


def test_the_torch_adam_fallback_is_also_the_reference(monkeypatch):
    """Where FlatAdam's self-check fails, torch's Adam is used: the same result."""
    monkeypatch.setattr(FlatAdam, "matches_torch", staticmethod(lambda *a, **k: False))
    body = sample("biped")
    ref, fast = _both(body, "Walker-v0", 5, seed=1)
    assert fast.curve == ref.curve and fast.policy == ref.policy


def test_the_per_step_log_density_fallback_is_also_the_reference(monkeypatch):
    """Where one log-density call per rollout would not give the per-step bits, one call per step runs:
    the same result."""
    monkeypatch.setattr(ppo, "rollout_log_prob_batches", lambda *a: False)
    ref, fast = _both(sample("biped"), "Walker-v0", 5, seed=1)
    assert fast.curve == ref.curve and fast.policy == ref.policy


@pytest.mark.parametrize("steps_per_call", [1, 3, 8])
def test_chunked_rollout_values_are_also_the_reference(monkeypatch, steps_per_call):
    """The rollout's critic values in calls of 1 step (the fallback), 3 (an uneven last call) or 8 steps'
    rows: the reference result wherever the check allows that size."""
    monkeypatch.setattr(ppo, "rollout_value_steps", lambda *a: steps_per_call)
    ref, fast = _both(sample("biped"), "Walker-v0", 5, seed=2)
    assert fast.curve == ref.curve and fast.policy == ref.policy


@pytest.mark.parametrize("obs_dim", [58, 134, 302])
def test_the_value_batch_size_checked_gives_the_per_step_bits(obs_dim):
    """Whatever size the check picks here, it gives every row the bits of one call per step, on other
    weights and observations than the check's own."""
    import torch

    k = ppo.rollout_value_steps(128, 4, obs_dim, (64, 64))
    assert 1 <= k <= 129
    gen = torch.Generator().manual_seed(99)
    layers = [(torch.randn(64, obs_dim, generator=gen) * 0.2, torch.randn(64, generator=gen)),
              (torch.randn(64, 64, generator=gen) * 0.2, torch.randn(64, generator=gen))]
    head = (torch.randn(1, 64, generator=gen), torch.randn(1, generator=gen))
    obs = torch.randn(129, 4, obs_dim, generator=gen)
    with torch.inference_mode():
        each = torch.stack([ppo._mlp_value(obs[t], layers, *head) for t in range(129)])
        assert torch.equal(ppo.rollout_values(obs, k, layers, *head), each)


def test_the_value_batch_check_can_fail(monkeypatch):
    """A critic whose rows depend on the call's size is caught: one call per step."""
    real = ppo._mlp_value
    monkeypatch.setattr(ppo, "_mlp_value", lambda x, *a: real(x, *a) + x.shape[0] * 1e-3)
    assert ppo.rollout_value_steps.__wrapped__(16, 4, 20, (8,)) == 1


@pytest.mark.parametrize("act_dim", [1, 7, 8, 9, 16, 33, 64])
def test_rollout_log_densities_batch_here(act_dim):
    """On this machine the rollout's log-densities in one call give the per-step bits (else the fallback
    above runs; this test says so), and the check compares real results: a perturbed batch differs."""
    import torch

    assert ppo.rollout_log_prob_batches(128, 4, act_dim)
    log_std = torch.full((act_dim,), 0.1)
    a, m = torch.randn(128, 4, act_dim), torch.zeros(128, 4, act_dim)
    two_var = 2.0 * (2.0 * log_std).exp()
    one = ppo._rollout_log_prob(a, m, two_var, log_std)
    assert one.shape == (128, 4)
    assert not torch.equal(one, ppo._rollout_log_prob(a * (1 + 1e-6), m, two_var, log_std))


def test_flat_adam_matches_torch_adam_here():
    """On this machine the flat buffer's kernels round as torch's per-parameter Adam (else the
    fallback above is what runs; this test says so)."""
    shapes = [(64, 34), (64,), (64, 64), (64,), (1, 64), (1,), (8, 64), (8,), (8,)]
    assert FlatAdam.matches_torch(shapes, 2.5e-4, 1e-5, steps=6)


def test_flat_adam_self_check_can_fail():
    """The self-check compares real results: a FlatAdam with another ε differs from torch's."""
    import torch

    shapes = [(5, 3), (3,)]
    gen = torch.Generator().manual_seed(0)
    ref = [torch.randn(s, generator=gen).requires_grad_() for s in shapes]
    mine = [p.detach().clone().requires_grad_() for p in ref]
    opt_ref, opt_flat = torch.optim.Adam(ref, lr=1e-3, eps=1e-5), FlatAdam(mine, lr=1e-3, eps=1e-3)
    for a, b in zip(ref, mine, strict=True):
        g = torch.randn(a.shape, generator=gen)
        a.grad, b.grad = g.clone(), g.clone()
    opt_ref.step()
    opt_flat.gather_grads()
    opt_flat.step()
    assert not all(torch.equal(a, b) for a, b in zip(ref, mine, strict=True))
    assert ppo.FlatAdam is FlatAdam


@pytest.mark.parametrize("split_learner", [False, True])
def test_two_cores_give_the_one_core_result_bit_for_bit(split_learner):
    """With the learner whole here, and split (its critic half in the first helper: ``ppo_critic``)."""
    cfg = ShortPPOConfig(total_timesteps=512 * 6, eval_interval=1)  # 7 updates, evaluations from update 3 on
    body = sample_body(5, np.random.default_rng(21))
    one = train(cfg, body, "Pusher-v0", 5, 2, Clock(), Clock(), cores=1)
    sim = Clock()
    two = train(cfg, body, "Pusher-v0", 5, 2, sim, Clock(), cores=2, split_learner=split_learner)
    assert len(one.curve) >= 3  # so the helpers ran some of the evaluation episodes
    assert two.curve == one.curve and two.policy == one.policy
    assert two.helper_cpu_s > 0 and one.helper_cpu_s == 0
    three = train(cfg, body, "Pusher-v0", 5, 2, Clock(), Clock(), cores=3, split_learner=split_learner)
    assert three.curve == one.curve and three.policy == one.policy  # groups of 2, 1, 1 envs


def test_evaluation_episodes_run_in_the_helpers_with_the_local_returns():
    """``TrainingEnvs.episodes`` deals the policies round-robin over this process and the helpers: each
    (return, steps) is the one-process result, in the policies' order, and the helpers' CPU for them is
    counted apart."""
    from autorobotist.evaluation.protocols.ppo_envs import EnvGroup, TrainingEnvs

    body = sample("biped")
    runs = [train(ShortPPOConfig(total_timesteps=512 * (k + 1), eval_interval=10**6), body, "Walker-v0", 5, k,
                  Clock(), Clock()) for k in range(3)]
    policies = [r.policy for r in runs]  # three different policies
    local = EnvGroup("Walker-v0", 5, body, 1.0, 1)
    try:
        expected = local.episodes(policies, 1000)
    finally:
        local.close()
    assert len({ret for ret, _ in expected}) == 3 and all(steps > 0 for _, steps in expected)
    split = TrainingEnvs("Walker-v0", 5, body, 1.0, 4, cores=3)
    try:
        assert split.episodes(policies, 1000) == expected  # policy 0 here, 1 and 2 in the two helpers
        assert split.episodes(policies[:1], 1000) == expected[:1]  # the helpers idle
    finally:
        split.close()
    assert split.helper_eval_cpu_s > 0
    assert split.helper_eval_cpu_s < split.helper_cpu_s
    broken = TrainingEnvs("Walker-v0", 5, body, 1.0, 4, cores=2)
    try:  # the second policy goes to the helper, which cannot read it
        with pytest.raises(RuntimeError, match="PPO env helper failed: ValueError"):
            broken.episodes([policies[0], b"not a policy"], 1000)
    finally:
        broken.close()


@pytest.mark.parametrize("cores", [1, 2])
def test_the_last_update_is_evaluated_when_no_other_was(cores):
    """No update meets the evaluation rule: the last one is evaluated, once, on any number of cores."""
    cfg = ShortPPOConfig(total_timesteps=512 * 2, eval_interval=10**6)
    result = train(cfg, sample("biped"), "Walker-v0", 5, 0, Clock(), Clock(), cores=cores)
    assert [j for j, _ in result.curve] == [cfg.last_update]


def test_the_learner_is_split_only_for_long_runs_on_several_cores(monkeypatch):
    """The helper's torch import (about 1.5 s) pays back only over many updates: by default a run of
    fewer than ``SPLIT_LEARNER_MIN_UPDATES`` updates, or on one core, keeps the learner whole."""
    from autorobotist.evaluation.protocols import ppo_envs

    seen: list[bool] = []
    real = ppo_envs.TrainingEnvs.__init__

    def spy(self, *args, critic=False, **kwargs):
        seen.append(critic)
        real(self, *args, critic=critic, **kwargs)

    monkeypatch.setattr(ppo_envs.TrainingEnvs, "__init__", spy)
    tiny = ShortPPOConfig(total_timesteps=512, eval_interval=1)  # 2 updates
    for cores in (1, 2):
        train(tiny, sample("biped"), "Walker-v0", 5, 0, Clock(), Clock(), cores=cores)
    monkeypatch.setattr(ppo, "SPLIT_LEARNER_MIN_UPDATES", 2)
    for cores in (1, 2):
        train(tiny, sample("biped"), "Walker-v0", 5, 0, Clock(), Clock(), cores=cores)
    assert seen == [False, False, False, True]


def test_cores_per_evaluation_reaches_the_protocol_through_the_pool():
    from autorobotist.evaluation import EvalJob, PoolExecutor
    from autorobotist.evaluation.protocols import make_protocol

    proto = make_protocol("ppo-short", {"total_timesteps": 1024, "eval_interval": 1})
    job = EvalJob(sample("biped"), "Walker-v0", 5, proto.name, proto.params(), 0)
    results = {}
    for cores in (1, 2):
        with PoolExecutor(workers=1, cores_per_eval=cores) as ex:
            [(_, res)] = list(ex.run([job]))
        assert res.error is None, res.error
        results[cores] = res
        assert res.details["cores"] == cores
    assert results[1].fitness == results[2].fitness
    assert results[1].details["eval_curve"] == results[2].details["eval_curve"]
    assert job.key == EvalJob(job.body, job.task, job.size, job.protocol, job.protocol_params, 0, cores=2).key


@pytest.mark.parametrize("bad", [0, -1, 257, True, 1.5])
def test_bad_cores_per_evaluation_is_refused(bad):
    from autorobotist.evaluation import PoolExecutor
    from autorobotist.evaluation.protocols.ppo_envs import TrainingEnvs

    with pytest.raises(ValueError, match="cores per evaluation"):
        PoolExecutor(workers=1, cores_per_eval=bad)
    if bad not in (257,):
        with pytest.raises(ValueError, match="cores per evaluation"):
            TrainingEnvs("Walker-v0", 5, sample("biped"), 1.0, 4, cores=bad)


def test_the_pool_packs_workers_by_cores_per_evaluation(monkeypatch):
    import os

    from autorobotist.evaluation import PoolExecutor

    monkeypatch.setattr(os, "cpu_count", lambda: 16)
    assert PoolExecutor(cores_per_eval=4).workers == 4
    assert PoolExecutor(cores_per_eval=3).workers == 5
    assert PoolExecutor().workers == 16
    assert PoolExecutor(cores_per_eval=32).workers == 1


def test_a_helper_steps_exactly_as_the_local_group_and_reports_its_failures():
    """The raw-bytes step transport: same observations (dtype too), rewards and ends as in-process; a
    helper's exception and a killed helper each surface as one RuntimeError naming the cause."""
    from autorobotist.evaluation.protocols.ppo_envs import EnvGroup, TrainingEnvs

    body = sample("biped")
    rng = np.random.default_rng(3)
    local = EnvGroup("Walker-v0", 5, body, 1.0, 4)
    split = TrainingEnvs("Walker-v0", 5, body, 1.0, 4, cores=2)
    try:
        a, b = local.reset([0, 1, 2, 3]), split.reset([0, 1, 2, 3])
        assert a.dtype == b.dtype and np.array_equal(a, b)
        act_dim = local.envs[0].low.shape[0]
        kept = None
        for k in range(60):
            acts = rng.uniform(-2, 2, size=(4, act_dim))
            result = split.step(acts)
            for x, y in zip(local.step(acts), result, strict=True):
                assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
            if k:  # on several cores the step's arrays are kept for the run, overwritten by each step
                assert all(y is z for y, z in zip(result, kept, strict=True))
            kept = result
        group = EnvGroup("Walker-v0", 5, body, 1.0, 2)  # a group's step into given arrays: the same bits
        other = EnvGroup("Walker-v0", 5, body, 1.0, 2)
        try:
            group.reset([5, 6]), other.reset([5, 6])
            out = group.step(np.zeros((2, act_dim)))
            other.step(np.zeros((2, act_dim)))
            for _ in range(40):
                acts = rng.uniform(-2, 2, size=(2, act_dim))
                into, fresh = group.step(acts, out=out), other.step(acts)
                assert all(x is y for x, y in zip(into, out, strict=True))
                for x, y in zip(into, fresh, strict=True):
                    assert x.dtype == y.dtype and x.tobytes() == y.tobytes()
        finally:
            group.close()
            other.close()
        helper = split.remotes[0]
        helper.send_step(np.zeros((2, act_dim + 3)))  # actions the helper's envs cannot take
        with pytest.raises(RuntimeError, match="PPO env helper failed: ValueError"):
            helper.recv_step()
    finally:
        local.close()
        split.close()
    killed = TrainingEnvs("Walker-v0", 5, body, 1.0, 4, cores=2)
    try:
        killed.reset([0, 1, 2, 3])
        killed.remotes[0].proc.kill()
        killed.remotes[0].proc.wait()
        with pytest.raises(RuntimeError, match=r"PPO env helper process died \(exit code -9\)"):
            killed.step(np.zeros((4, act_dim)))
    finally:
        killed.close()


def test_helpers_start_while_the_local_group_is_built_and_are_closed_when_it_fails(monkeypatch):
    """Helpers are started first (their imports overlap the local envs' creation); a local group that
    fails to build leaves no helper running, and the error is the local one."""
    from autorobotist.evaluation.protocols import ppo_envs

    started = count_spawns(monkeypatch)
    monkeypatch.setenv("AUTOROBOTIST_FUSED_STEP", "bogus")  # the local FusedEnv refuses it
    with pytest.raises(ValueError, match="AUTOROBOTIST_FUSED_STEP must be one of"):
        ppo_envs.TrainingEnvs("Walker-v0", 5, sample("biped"), 1.0, 4, cores=3)
    assert len(started) == 2 and all(p.poll() is not None for p in started)


def test_a_clean_run_hands_its_helper_to_the_next_run_with_the_same_bits(monkeypatch):
    """A run that ends cleanly keeps its helper (envs and critic dropped) for this process's next run,
    which starts no process and gives a fresh helper's result bit for bit; each run reports its own
    helper CPU."""
    from autorobotist.evaluation.protocols import ppo_envs

    ppo_envs.close_kept()
    started = count_spawns(monkeypatch)
    cfg = ShortPPOConfig(total_timesteps=512 * 3, eval_interval=1)
    body = sample_body(5, np.random.default_rng(8))
    one = train(cfg, body, "Carrier-v0", 5, 1, Clock(), Clock(), cores=1)
    first = train(cfg, body, "Carrier-v0", 5, 1, Clock(), Clock(), cores=2, split_learner=True)
    assert len(started) == 1 and [h.proc for h in ppo_envs._kept] == started
    second = train(cfg, body, "Carrier-v0", 5, 1, Clock(), Clock(), cores=2, split_learner=True)
    other = train(cfg, sample("biped"), "Walker-v0", 5, 1, Clock(), Clock(), cores=2, split_learner=True)
    assert len(started) == 1 and started[0].poll() is None  # the same helper served all three
    assert first.curve == one.curve == second.curve and first.policy == one.policy == second.policy
    assert other.curve == train(cfg, sample("biped"), "Walker-v0", 5, 1, Clock(), Clock(), cores=1).curve
    assert 0 < second.helper_cpu_s < first.helper_cpu_s  # the first run's included the helper's imports
    ppo_envs.close_kept()
    assert ppo_envs._kept == [] and started[0].wait(timeout=10) == 0


def test_a_failed_run_closes_its_helpers(monkeypatch):
    """A run that raises ends its helpers: none is kept, since its state is unknown."""
    from autorobotist.evaluation.protocols import ppo_envs

    ppo_envs.close_kept()
    started = count_spawns(monkeypatch)

    def broken(*a, **k):
        raise RuntimeError("the update broke")

    monkeypatch.setattr(ppo, "combined_coefficient", broken)
    with pytest.raises(RuntimeError, match="the update broke"):
        train(ShortPPOConfig(total_timesteps=512, eval_interval=1), sample("biped"), "Walker-v0", 5, 0, Clock(),
              Clock(), cores=2, split_learner=True)
    assert len(started) == 1 and started[0].wait(timeout=10) is not None
    assert ppo_envs._kept == []


def test_kept_helpers_are_used_only_alive_with_the_same_environment_and_up_to_the_limit(monkeypatch):
    """A kept helper that has died, or that started under another environment (e.g. another
    ``AUTOROBOTIST_SIMULATOR``; not a variable a library sets on itself, ``SELF_SET_ENV``), is not used: a
    new one is started; ``MAX_KEPT`` bounds the kept ones (the oldest ends), and 0 keeps none."""
    from autorobotist.evaluation.protocols import ppo_envs
    from autorobotist.evaluation.protocols.ppo_envs import TrainingEnvs

    ppo_envs.close_kept()
    started = count_spawns(monkeypatch)
    body = sample("biped")

    def run(keep: bool = True) -> None:
        envs = TrainingEnvs("Walker-v0", 5, body, 1.0, 4, cores=2)
        envs.reset([0, 1, 2, 3])
        envs.step(np.zeros((4, envs.local.envs[0].low.shape[0])))
        envs.close(keep=keep)

    run()
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", "/tmp/set-by-torch")  # set by torch during a first run
    run()
    assert len(started) == 1  # kept, then used
    started[0].kill()
    started[0].wait()
    run()
    assert len(started) == 2  # the dead one was dropped
    monkeypatch.setenv("AUTOROBOTIST_BENCH_MARKER", "other")
    run()
    assert len(started) == 3  # another environment: a new helper; both are kept now
    assert [h.proc for h in ppo_envs._kept] == started[1:]
    monkeypatch.setattr(ppo_envs, "MAX_KEPT", 1)
    run()
    assert len(started) == 3 and [h.proc for h in ppo_envs._kept] == [started[2]]
    assert started[1].wait(timeout=10) == 0  # the oldest ended when the limit was reached
    monkeypatch.setattr(ppo_envs, "MAX_KEPT", 0)
    run()
    assert ppo_envs._kept == [] and started[2].wait(timeout=10) == 0


def test_the_reference_loop_imports_no_private_part_of_the_fast_loop():
    """The reference writes the recipe's pieces itself: a bug in a fast-loop helper cannot pass on both sides."""
    import ast
    from pathlib import Path

    from autorobotist.evaluation.protocols import ppo_reference

    tree = ast.parse(Path(ppo_reference.__file__).read_text())
    imported = [(node.module, alias.name) for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
                for alias in node.names if (node.module or "").startswith("autorobotist.")]
    assert imported and not [(m, n) for m, n in imported if n.startswith("_")]
    assert ("autorobotist.evaluation.protocols.ppo", "ActionOffset") in imported
