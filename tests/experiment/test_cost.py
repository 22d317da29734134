"""The dry-run's wall time (issue 20): each run's critical path, the experiment's longest chain, and
wall = max(core-hours / workers, critical path)."""

from __future__ import annotations

import math
import re

import pytest

from autorobotist.cli.main import main
from autorobotist.experiment import ExperimentSpec, plan_experiment
from autorobotist.experiment.cost import (
    ENV_SIDE_PY_S_PER_STEP,
    ENV_SIDE_S_PER_STEP,
    LEARNER_S_PER_STEP,
    LEARNER_S_PER_STEP_OTHER,
    LLM_LATENCY_S,
    LOCKSTEP_SHARE,
    MEDIAN_VOXELS,
    MULTI_LEARNER_S_PER_STEP,
    OTHER_LLM_CALLS,
    RunPath,
    eval_cost,
    experiment_wall_s,
    llm_phase_s,
    run_path,
)
from autorobotist.experiment.plan import critical_path, estimate
from autorobotist.experiment.spec import ExperimentError


def test_llm_phase_is_rounds_of_concurrent_propose_calls_then_the_others_in_sequence():
    assert llm_phase_s(30.0, 5, 1, 4.3) == pytest.approx(30 * 9.3)
    assert llm_phase_s(30.0, 5, 4, 4.3) == pytest.approx(30 * 6.3)  # 4 at once, then the fifth
    assert llm_phase_s(30.0, 5, 5, 4.3) == pytest.approx(30 * 5.3)
    assert llm_phase_s(30.0, 5, 64, 4.3) == pytest.approx(30 * 5.3)
    assert llm_phase_s(0.0, 5, 1, 4.3) == 0.0
    with pytest.raises(ValueError):
        llm_phase_s(30.0, 5, 0, 4.3)


def test_a_runs_path_is_generations_times_slowest_body_plus_llm():
    p = run_path(30, 600.0, 150.0)
    assert p.seconds == 30 * 750.0
    assert run_path(0, 600.0).seconds == 0.0
    with pytest.raises(ValueError):
        run_path(-1, 600.0)


def test_cores_per_evaluation_spread_only_the_training_envs():
    """On c cores the training envs' part takes its 1/c share × (1 + the measured lock-step share), and the
    learner's wall changes by the measured amount for its kind (split in runs of 256 updates or more)."""
    c = eval_cost("paper", {}, "Walker-v0", 5, simulator="patched")
    learner_and_eval = c.seconds - c.parallel_s
    assert learner_and_eval > 0 and c.parallel_s > 0 and c.groups == 4
    assert c.lockstep == LOCKSTEP_SHARE[0] and 0 <= c.lockstep < 0.5
    assert c.several_s == pytest.approx(1001 * 512 * MULTI_LEARNER_S_PER_STEP["split"][0])
    assert c.wall_s(1) == pytest.approx(c.seconds)
    spread = c.parallel_s * (1 + LOCKSTEP_SHARE[0])
    assert c.wall_s(2) == pytest.approx(learner_and_eval + spread / 2 + c.several_s)
    assert c.wall_s(8) == pytest.approx(learner_and_eval + spread / 4 + c.several_s)  # at most one core per env
    assert c.wall_s(2) < c.wall_s(1)
    assert c.wall_s(2, slowest=True) < c.slowest_s
    assert c.wall_s(1, slowest=True) == pytest.approx(c.slowest_s)
    with pytest.raises(ValueError):
        c.wall_s(0)
    short = eval_cost("ppo-short", {"total_timesteps": 512 * 40}, "Walker-v0", 10, simulator="patched")
    assert short.several_s == pytest.approx(41 * 512 * MULTI_LEARNER_S_PER_STEP["whole"][1])  # below 256 updates
    assert short.lockstep == LOCKSTEP_SHARE[1]
    ol = eval_cost("open-loop", {}, "Walker-v0", 5)
    assert ol.wall_s(4) == pytest.approx(ol.seconds)  # one core: nothing to spread


def test_the_split_learners_threshold_is_the_training_loops():
    from autorobotist.evaluation.protocols import ppo
    from autorobotist.experiment import cost

    assert cost.SPLIT_LEARNER_MIN_UPDATES == ppo.SPLIT_LEARNER_MIN_UPDATES


def test_the_learner_is_priced_per_task_and_a_task_without_a_row_at_the_median():
    from autorobotist.tasks.registry import TASKS

    assert set(LEARNER_S_PER_STEP) == set(TASKS)
    for k in (0, 1):
        values = sorted(v[k] for v in LEARNER_S_PER_STEP.values())
        assert LEARNER_S_PER_STEP_OTHER[k] == pytest.approx(values[len(values) // 2])
    steps = 1001 * 512
    for task in ("Walker-v0", "BridgeWalker-v0"):
        c = eval_cost("paper", {}, task, 5, simulator="patched")
        assert f"{1e3 * LEARNER_S_PER_STEP[task][0]:.3f} ms learner" in c.basis
        assert c.seconds - c.sim_s == pytest.approx(
            steps * LEARNER_S_PER_STEP[task][0] + c.env_steps * ENV_SIDE_S_PER_STEP[0])


def test_experiment_wall_is_the_larger_of_spread_work_and_the_critical_path():
    assert experiment_wall_s(1000.0, 10, 50.0) == 100.0  # work-bound
    assert experiment_wall_s(1000.0, 100, 50.0) == 50.0  # path-bound: more workers do not help
    assert experiment_wall_s(1000.0, 0, 0.0) == 1000.0


def test_the_slowest_body_is_a_full_grid_scaling_only_the_simulation():
    c = eval_cost("paper", {}, "Walker-v0", 5, simulator="stock")
    learner = c.seconds - c.sim_s
    steps = 1001 * 512
    eval_steps = c.env_steps - steps  # the evaluation episodes go through the same fused env step
    # the stock build has no C++ half of the env step: its env side is the numpy pieces'
    assert learner == pytest.approx(steps * LEARNER_S_PER_STEP["Walker-v0"][0]
                                    + (steps + eval_steps) * ENV_SIDE_PY_S_PER_STEP[0])
    assert c.slowest_s == pytest.approx(learner + c.sim_s * 25 / MEDIAN_VOXELS[5])
    patched = eval_cost("paper", {}, "Walker-v0", 5, simulator="patched")
    assert patched.seconds - patched.sim_s == pytest.approx(
        steps * LEARNER_S_PER_STEP["Walker-v0"][0] + (steps + eval_steps) * ENV_SIDE_S_PER_STEP[0])
    ten = eval_cost("open-loop", {}, "Walker-v0", 10, simulator="stock")
    assert ten.slowest_s == pytest.approx(ten.seconds * 100 / MEDIAN_VOXELS[10])
    assert eval_cost("debug", {"delay_s": 2.0}, "Walker-v0", 5).slowest_s == 2.0


def _spec(**extra) -> ExperimentSpec:
    d = {"name": "t", "protocol": "paper", "budgets": 50, "tasks": ["Walker-v0"], "sizes": [5, 10],
         "variants": [{"name": "ga", "method": "ga", "sizes": [5]},
                      {"name": "auto", "method": "auto", "sizes": [5], "options": {"llm": "openai:m"}},
                      {"name": "ref", "method": "auto", "sizes": [10],
                       "options": {"llm": "openai:m", "import_library_from": "auto", "llm_concurrency": 2}}]}
    d.update(extra)
    return ExperimentSpec.from_dict(d)


def test_the_critical_path_chains_a_transfer_run_after_its_source(tmp_path, monkeypatch):
    monkeypatch.setenv("AUTOROBOTIST_SIMULATOR", "stock")
    spec = _spec()
    plan = plan_experiment(spec, tmp_path)
    est = estimate(spec, plan, llm_latency_s=20.0)
    c5 = eval_cost("paper", spec.params, "Walker-v0", 5, "stock")
    c10 = eval_cost("paper", spec.params, "Walker-v0", 10, "stock")
    gens = math.ceil(50 / 25)
    ga = est.paths["Walker-v0-5x5-ga-s0"]
    assert ga == RunPath(gens, c5.slowest_s, 0.0)  # no LLM
    auto = est.paths["Walker-v0-5x5-auto-s0"]
    assert auto.llm_s == pytest.approx(20.0 * (1 + OTHER_LLM_CALLS[5]))  # 5 proposes at the default 5
    ref = est.paths["Walker-v0-10x10-ref-s0"]
    assert ref.llm_s == pytest.approx(20.0 * (3 + OTHER_LLM_CALLS[10]))  # concurrency 2: three rounds
    assert ref.body_s == pytest.approx(c10.slowest_s)
    assert est.chain == ["Walker-v0-5x5-auto-s0", "Walker-v0-10x10-ref-s0"]
    assert est.critical_s == pytest.approx(auto.seconds + ref.seconds)
    assert est.wall_s(10**6) == pytest.approx(est.critical_s)
    assert est.wall_s(1) == pytest.approx(est.core_s_todo)
    assert estimate(spec, plan, 0.0).paths["Walker-v0-5x5-auto-s0"].llm_s == 0.0
    assert estimate(spec, plan).llm_latency_s == LLM_LATENCY_S


def test_cores_per_eval_shortens_the_path_not_the_core_hours(tmp_path):
    one, two = _spec(), _spec(cores_per_eval=2)
    e1 = estimate(one, plan_experiment(one, tmp_path))
    e2 = estimate(two, plan_experiment(two, tmp_path))
    assert e2.core_s == e1.core_s
    k = "Walker-v0-5x5-ga-s0"
    c = eval_cost("paper", one.params, "Walker-v0", 5)
    assert e1.paths[k].body_s == pytest.approx(c.slowest_s)
    assert e2.paths[k].body_s == pytest.approx(c.wall_s(2, slowest=True))
    assert e1.paths[k].body_s / 2 < e2.paths[k].body_s < e1.paths[k].body_s  # the learner is not spread
    assert e2.held_s_todo > e2.core_s_todo == e1.core_s_todo == e1.held_s_todo  # 2 cores held per evaluation


@pytest.mark.parametrize("bad", [0, 257, 2.5, True, "2", None])
def test_cores_per_eval_must_be_an_integer_in_the_executors_bound(bad):
    from autorobotist.evaluation.engine import MAX_CORES_PER_EVAL

    with pytest.raises(ExperimentError, match=rf"cores_per_eval must be an integer 1\.\.{MAX_CORES_PER_EVAL}"):
        _spec(cores_per_eval=bad)
    assert _spec(cores_per_eval=MAX_CORES_PER_EVAL).cores_per_eval == MAX_CORES_PER_EVAL


def test_finished_runs_and_chains_drop_out():
    from autorobotist.experiment.plan import PlannedRun

    class V:
        kind = "search"

    a = PlannedRun("a", "Walker-v0", 5, V(), 0, None, 50, None)  # type: ignore[arg-type]
    b = PlannedRun("b", "Walker-v0", 10, V(), 0, None, 50, None, source_key="a")  # type: ignore[arg-type]
    paths = {"a": RunPath(2, 100.0, 0.0), "b": RunPath(2, 300.0, 0.0)}
    assert critical_path([a, b], paths) == (["a", "b"], 800.0)
    paths["a"] = RunPath(0, 0.0, 0.0)  # the source is finished: the chain is the dependant alone
    assert critical_path([a, b], paths) == (["b"], 600.0)
    assert critical_path([], {}) == ([], 0.0)


def test_the_dry_run_prints_the_critical_path_and_bounded_walls(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("AUTOROBOTIST_SIMULATOR", "stock")
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.setenv("OPENAI_BASE_URL", "http://127.0.0.1:9/v1")
    cfg = tmp_path / "t.yaml"
    cfg.write_text("name: t\nprotocol: paper\nbudgets: 50\ntasks: [Walker-v0]\nsizes: [5]\ncores_per_eval: 2\n"
                   "variants:\n  - {name: auto, method: auto, options: {llm: 'openai:m'}}\n")
    assert main(["experiment", str(cfg), "--dry-run", "--out", str(tmp_path / "x"), "--llm-latency", "60"]) == 0
    text = capsys.readouterr().out
    assert re.search(r"critical path ≈ [\d.]+ (min|h)", text)
    assert re.search(r"Walker-v0-5x5-auto-s0: 2 generations × \(slowest body [\d.]+ min \+ LLM 5\.3 min\)", text)
    assert "on cores_per_eval 2:" in text and "60 s per call (--llm-latency)" in text
    assert "256 workers ≈" in text and ", the critical path" in text
    with pytest.raises(SystemExit) as exc:
        main(["experiment", str(cfg), "--dry-run", "--llm-latency", "-1"])
    assert exc.value.code == 2
    assert "--llm-latency: must be a finite number of seconds >= 0, got '-1'" in capsys.readouterr().err


def test_propose_calls_per_generation_follow_the_agent_options(tmp_path):
    def llm_s(options: dict) -> float:
        spec = ExperimentSpec.from_dict({"name": "t", "protocol": "debug", "budgets": 50, "tasks": ["Walker-v0"],
                                         "variants": [{"name": "a", "method": "auto",
                                                       "options": {"llm": "openai:m", **options}}]})
        return estimate(spec, plan_experiment(spec, tmp_path), 10.0).paths["Walker-v0-5x5-a-s0"].llm_s

    other = OTHER_LLM_CALLS[5]
    assert llm_s({"llm_concurrency": 1}) == pytest.approx(10.0 * (5 + other))  # elite_k = 5 parents
    assert llm_s({"llm_concurrency": 1, "elite_k": 8}) == pytest.approx(10.0 * (8 + other))
    assert llm_s({"llm_concurrency": 1, "path_a": 2}) == pytest.approx(10.0 * (2 + other))  # 2 slots, 2 parents
    assert llm_s({"llm_concurrency": 3, "elite_k": 8}) == pytest.approx(10.0 * (3 + other))
    assert llm_s({"llm": "offline"}) == 0.0


def test_ppo_training_is_priced_at_the_measured_training_floor():
    """PPO's simulator cost is the floor measured on a PPO run's own actions (not bench_sim's random ones);
    the installed patched build costs that times its measured gain over the build the floors were measured
    on; the stock build costs the floor times the measured patched/stock ratio (of that older build)."""
    from autorobotist.experiment.cost import PATCHED_SPEEDUP, PHYSICS_GAIN, TRAIN_SIM_S_PER_STEP

    steps = 1001 * 512
    for task, size, k in (("Walker-v0", 5, 0), ("Carrier-v0", 10, 1)):
        patched = eval_cost("paper", {}, task, size, simulator="patched")
        stock = eval_cost("paper", {}, task, size, simulator="stock")
        train = TRAIN_SIM_S_PER_STEP[task][k]
        assert 0.8 < PHYSICS_GAIN[task][k] <= 1.0
        assert patched.parallel_sim_s == pytest.approx(steps * train * PHYSICS_GAIN[task][k])
        assert stock.parallel_sim_s == pytest.approx(steps * train * PATCHED_SPEEDUP[task][k])
        assert f"{1e3 * train * PHYSICS_GAIN[task][k]:.2f} ms in the simulator" in patched.basis


def test_paper_decay_is_priced_as_paper():
    """Only the learning rate differs: the same updates, steps and evaluation episodes."""
    from autorobotist.evaluation.protocols import make_protocol

    for task, size in (("Walker-v0", 5), ("Carrier-v0", 10)):
        paper = eval_cost("paper", make_protocol("paper").params(), task, size)
        decay = eval_cost("paper-decay", make_protocol("paper-decay").params(), task, size)
        assert not decay.guess and decay.seconds == paper.seconds and decay.env_steps == paper.env_steps
