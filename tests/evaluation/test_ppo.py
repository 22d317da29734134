"""The ``paper`` / ``ppo-short`` PPO (EvoGym 1.0's recipe) on the real simulator with tiny budgets."""

import json
import math

import numpy as np
import pytest

from autorobotist.design.body import Body
from autorobotist.design.samples import sample
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.evaluation.protocols.ppo import (
    ActionOffset,
    Normalizer,
    PolicyController,
    PPOConfig,
    RunningMeanStd,
    ShortPPOConfig,
)
from autorobotist.evaluation.types import canonical_json

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")

# U = 2: updates j = 0, 1, 2 (3 x 512 steps); Walker episodes are 500 steps, so training episodes have
# finished by j = 2 and only the last update is evaluated (by the "> 1 finished episode" rule).
TINY = {"total_timesteps": 1024, "eval_interval": 1}
RECORD_KEYS = {"protocol", "params", "seed", "versions", "cpu", "env_steps"}


# ----- the recipe's numbers ----------------------------------------------------------------------
def test_paper_params_are_evogym1s():
    p = make_protocol("paper").params()
    assert p["version"] == 2
    assert p["total_timesteps"] == 512_000 and p["n_envs"] == 4 and p["n_steps"] == 128
    assert p["batch_size"] == 128 and p["n_epochs"] == 4 and p["adam_eps"] == 1e-5
    assert p["learning_rate"] == 2.5e-4 and p["lr_schedule"] == "evogym1"
    assert p["clip_range"] == 0.1 and p["clip_value_loss"] is True
    assert p["gamma"] == 0.99 and p["gae_lambda"] == 0.95
    assert p["ent_coef"] == 0.01 and p["vf_coef"] == 0.5 and p["max_grad_norm"] == 0.5
    assert p["action_offset"] == 1.0 and p["action_head_gain"] == 1.0
    assert p["normalize_observations"] is True and p["normalize_rewards"] is True
    assert p["clip_obs"] == 10.0 and p["clip_reward"] == 10.0 and p["eval_interval"] == 50
    cfg = PPOConfig()
    assert cfg.last_update == 1000 and cfg.n_updates == 1001  # E1: TerminationCondition(1000)


def test_learning_rate_schedules():
    e1 = PPOConfig()
    assert e1.learning_rate_at(0) == 2.5e-4
    assert e1.learning_rate_at(1000) == pytest.approx(2.5e-4 * (1 - 1000 / 19531))  # ≈ 2.37e-4
    to_zero = PPOConfig(lr_schedule="linear-to-zero")
    assert to_zero.learning_rate_at(1001) == pytest.approx(0.0, abs=1e-12)
    assert PPOConfig(lr_schedule="constant").learning_rate_at(700) == 2.5e-4
    # the default schedule does not depend on the budget: a short run is a prefix of a long one
    assert ShortPPOConfig().learning_rate_at(37) == PPOConfig().learning_rate_at(37)


def test_paper_accepts_its_own_record_but_no_changes():
    own = json.loads(canonical_json(make_protocol("paper").params()))
    assert make_protocol("paper", own).params() == make_protocol("paper").params()
    with pytest.raises(ValueError, match=r"total_timesteps.*ppo-short"):
        make_protocol("paper", {"total_timesteps": 1024})


def test_paper_decay_is_paper_with_the_rate_going_to_zero():
    paper, decay = make_protocol("paper").params(), make_protocol("paper-decay").params()
    assert decay["lr_schedule"] == "linear-to-zero"
    assert {k: v for k, v in decay.items() if k != "lr_schedule"} == {
        k: v for k, v in paper.items() if k != "lr_schedule"}
    cfg = make_protocol("paper-decay").config
    assert cfg.learning_rate_at(0) == 2.5e-4 and cfg.learning_rate_at(1000) == pytest.approx(2.5e-4 / 1001)
    own = json.loads(canonical_json(decay))
    assert make_protocol("paper-decay", own).params() == decay
    with pytest.raises(ValueError, match=r"'paper-decay' is fixed.*lr_schedule"):
        make_protocol("paper-decay", {"lr_schedule": "evogym1"})
    from autorobotist.evaluation.types import EvalJob

    body = sample("biped")
    assert EvalJob(body, "Walker-v0", 5, "paper", paper).key != EvalJob(body, "Walker-v0", 5, "paper-decay", decay).key


def test_records_of_the_withdrawn_recipe_are_refused():
    v1 = {"total_timesteps": 512_000, "n_envs": 4, "n_steps": 128, "batch_size": 128, "n_epochs": 4,
          "learning_rate": 2.5e-4, "lr_schedule": "linear", "clip_range": 0.1, "gamma": 0.99, "gae_lambda": 0.95,
          "ent_coef": 0.01, "vf_coef": 0.5, "max_grad_norm": 0.5, "net_arch": [64, 64], "eval_interval": 50,
          "normalize_observations": False}
    for name in ("paper", "ppo-short"):
        with pytest.raises(ValueError, match=r"version 2.*version 1"):
            make_protocol(name, v1)
    with pytest.raises(ValueError, match="version 3"):
        make_protocol("ppo-short", {"version": 3})


def test_version_is_part_of_the_cache_key():
    from autorobotist.evaluation.types import EvalJob

    body = sample("biped")
    params = make_protocol("ppo-short").params()
    old = {k: v for k, v in params.items() if k != "version"}
    assert EvalJob(body, "Walker-v0", 5, "ppo-short", params).key != EvalJob(body, "Walker-v0", 5, "ppo-short", old).key


@pytest.mark.parametrize(
    ("params", "pattern"),
    [
        ({"learning_rate": float("nan")}, "learning_rate must be a finite number"),
        ({"gamma": 1.5}, "gamma must be <= 1"),
        ({"clip_range": 0}, "clip_range must be > 0"),
        ({"ent_coef": -0.1}, "ent_coef must be >= 0"),
        ({"total_timesteps": 0}, "total_timesteps must be an integer >= 1"),
        ({"n_envs": 2.5}, "n_envs must be an integer"),
        ({"normalize_rewards": "yes"}, "normalize_rewards must be true or false"),
        ({"lr_schedule": "linear"}, "lr_schedule must be one of"),
        ({"batch_size": 100}, "batch_size 100 must divide"),
        ({"action_offset": float("inf")}, "action_offset must be a finite number"),
    ],
)
def test_bad_params_name_the_problem(params, pattern):
    with pytest.raises(ValueError, match=pattern):
        make_protocol("ppo-short", params)


# ----- the pieces ----------------------------------------------------------------------------------
def test_action_offset_maps_policy_space_to_the_simulators():
    from autorobotist.tasks.envs import make_env

    env = ActionOffset(make_env("Walker-v0", 5, sample("biped")), 1.0)
    try:
        assert np.allclose(env.action_space.low, -0.4) and np.allclose(env.action_space.high, 0.6)
        a = np.array([0.0, -0.4, 0.6, -3.0, 2.0] + [0.1] * (env.action_space.shape[0] - 5))
        out = env.action(a)
        assert out[:5].tolist() == pytest.approx([1.0, 0.6, 1.6, 0.6, 1.6])
    finally:
        env.close()


def test_running_mean_std_matches_the_batch_statistics():
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 2.0, size=(400, 3))
    rms = RunningMeanStd((3,))
    for chunk in np.split(data, 100):
        rms.update(chunk)
    # the 1e-4 prior count (mean 0, var 1) is negligible against 400 samples
    assert np.allclose(rms.mean, data.mean(0), atol=1e-5) and np.allclose(rms.var, data.var(0), atol=1e-4)


def test_reward_normaliser_divides_by_the_return_std_and_restarts_at_episode_ends():
    norm = Normalizer(2, 2, PPOConfig())
    r = np.array([0.5, -0.25])
    out = norm.rewards(r, np.array([False, True]))
    assert np.allclose(out, r / np.sqrt(norm.ret_rms.var + 1e-8))
    assert norm.ret.tolist() == [0.5, 0.0]  # the second env's return restarts after its episode ended
    norm_off = Normalizer(2, 2, PPOConfig(normalize_rewards=False, normalize_observations=False))
    assert norm_off.rewards(r, np.array([False, False])) is r
    obs = np.ones((2, 2))
    assert norm_off.observations(obs, update=True) is obs


# ----- training ------------------------------------------------------------------------------------
def test_ppo_short_is_deterministic_and_records_details():
    body = sample("biped")
    a = make_protocol("ppo-short", TINY).evaluate(body, "Walker-v0", 5, seed=3)
    b = make_protocol("ppo-short", TINY).evaluate(body, "Walker-v0", 5, seed=3)
    assert math.isfinite(a.fitness) and a.fitness == b.fitness
    assert a.details["eval_curve"] == b.details["eval_curve"]
    assert [u for u, _ in a.details["eval_curve"]] == [2]  # no finished training episode before j = 2
    assert a.fitness == max(r for _, r in a.details["eval_curve"])
    assert a.env_steps == a.details["env_steps"] == 3 * 512 and a.details["n_updates"] == 3
    assert a.details["eval_env_steps"] == 500  # one full-length Walker episode
    assert set(a.details) >= RECORD_KEYS and "torch" in a.details["versions"]
    import torch

    assert a.details["cpu"].endswith(f"({torch.backends.cpu.get_cpu_capability()})")  # the model and torch's ISA
    assert a.details["params"]["version"] == 2
    assert a.details["sim_s"] > 0 and a.details["learner_s"] > 0
    assert a.artifacts["policy"] == b.artifacts["policy"]
    json.dumps(a.details)


def test_a_short_run_is_an_exact_prefix_of_a_longer_one():
    body = sample("biped")
    short = make_protocol("ppo-short", {"total_timesteps": 2048, "eval_interval": 2}).evaluate(body, "Walker-v0", 5, 1)
    long = make_protocol("ppo-short", {"total_timesteps": 3072, "eval_interval": 2}).evaluate(body, "Walker-v0", 5, 1)
    # 500-step episodes first finish in update j = 3, so j = 2 is not evaluated (E1's rule)
    assert [u for u, _ in long.details["eval_curve"]] == [4, 6]
    assert long.details["eval_curve"][:1] == short.details["eval_curve"]


def test_the_kept_policy_reproduces_its_evaluation_episode():
    from autorobotist.report.rollout import simulate

    body = sample("biped")
    out = make_protocol("ppo-short", TINY).evaluate(body, "Walker-v0", 5, seed=0)
    ctrl = PolicyController(out.artifacts["policy"])
    assert ctrl.meta["update"] == out.details["best_update"] and ctrl.meta["body_hash"] == body.hash
    traj = simulate("Walker-v0", 5, body, ctrl, seed=0, steps=500)
    assert traj.episode_return == out.fitness  # bit for bit: the same controller, the same simulator


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_the_policy_learns_to_move_the_biped(seed):
    """Smoke test that the recipe trains: ≥ 0.1 within 40-80 updates on each of two seeds (here 51 updates,
    evaluated every 10; frozen at 0.6 this biped scores 0.0007, at 1.0 0.0057). It proves the policy moves,
    nothing about fidelity: early scores swing tenfold between near-identical recipes."""
    body = Body.from_text("RRRRR\nRHRHR\nRV.VR\nRV.VR\nHH.HH")
    out = make_protocol("ppo-short", {"total_timesteps": 50 * 512, "eval_interval": 10}).evaluate(
        body, "Walker-v0", 5, seed)
    assert out.fitness >= 0.1, out.details["eval_curve"]
