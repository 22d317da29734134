"""The rung screen: every body trained to a rung of R env steps, the best k of each generation to the full budget.

Tiny budgets: ``ppo-short`` of 3,072 steps (updates 0..6) with an evaluation after every update, a rung of
2,048 steps (updates 0..4; Walker's first training episodes end in update 3, so the rung holds two
scheduled evaluations), one generation of 4 bodies, 2 promoted.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from autorobotist.evaluation.engine import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.experiment.spec import ExperimentError, ExperimentSpec
from autorobotist.run.config import RunConfig
from autorobotist.run.loop import Observer
from autorobotist.run.rung import RungScreen, RungScreenError, check_rung_screen, parse_rung_flag
from autorobotist.run.runner import resume_run, start_run
from autorobotist.run.summary import read_summary
from autorobotist.store.run import EvalRecord, RunStore

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from run_reads import n_evals

FULL = 3072
RUNG = 2048
KEEP = 2
POP = 4
PARAMS = make_protocol("ppo-short", {"total_timesteps": FULL, "eval_interval": 1}).params()
STORED = json.loads(json.dumps(PARAMS))
"""The parameters as a run record reads them back (JSON: tuples are lists)."""


def _config(screen: dict[str, int] | None) -> RunConfig:
    return RunConfig("Walker-v0", 5, "ga", POP, "ppo-short", dict(PARAMS), 0, POP, {}, screen)


def _records(path: Path) -> list[EvalRecord]:
    with RunStore.open(path, readonly=True) as store:
        return store.evaluations()


class _Told(Observer):
    """Captures the fitness values the searcher was told, per generation: shape (n,) each."""

    def __init__(self) -> None:
        self.told: list[list[float | None]] = []

    def on_generation(self, generation, searcher, evaluated) -> None:
        self.told.append([e.fitness for e in evaluated])


class _StopAtPromotion(Observer):
    """Raises KeyboardInterrupt after the first promoted body's full evaluation is committed."""

    def on_promoted(self, generation, batch_pos, evaluated, result) -> None:
        raise KeyboardInterrupt


class _Count(Observer):
    """Counts rung results and promoted full results of one session."""

    def __init__(self) -> None:
        self.rung = 0
        self.full = 0

    def on_result(self, generation, batch_pos, evaluated, result) -> None:
        self.rung += 1

    def on_promoted(self, generation, batch_pos, evaluated, result) -> None:
        self.full += 1


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict:
    """An unscreened run and the same run screened (rung 2,048, keep 2), one generation each."""
    root = tmp_path_factory.mktemp("rung")
    told = _Told()
    start_run(_config(None), root / "plain", executor=InlineExecutor(), progress=False)
    start_run(_config({"steps": RUNG, "keep": KEEP}), root / "screened", executor=InlineExecutor(), progress=False,
              observers=[told])
    return {"root": root, "plain": _records(root / "plain"), "screened": _records(root / "screened"),
            "told": told.told}


def _prefix_best(rec: EvalRecord, last_update: int) -> float:
    """The best evaluation of ``rec``'s curve up to update ``last_update`` (first of equal maxima)."""
    return max(r for j, r in rec.details["eval_curve"] if j <= last_update)


def test_promoted_bodies_get_their_unscreened_fitness_and_pruned_ones_their_rung_prefix(runs):
    plain, screened = runs["plain"], runs["screened"]
    assert [r.body_hash for r in plain] == [r.body_hash for r in screened]  # generation 0 does not see fitness
    promoted = [r for r in screened if not r.details["rung"]]
    pruned = [r for r in screened if r.details["rung"]]
    assert len(promoted) == KEEP and len(pruned) == POP - KEEP
    for rec in promoted:
        base = plain[rec.eval_index]
        assert rec.fitness == base.fitness  # exact: the full protocol from the start, same seed
        assert rec.details["eval_curve"] == base.details["eval_curve"]
        assert rec.details["rung_fitness"] == _prefix_best(base, RUNG // 512)
    for rec in pruned:
        assert rec.fitness == _prefix_best(plain[rec.eval_index], RUNG // 512)  # the full run's prefix, exactly
        assert rec.details["eval_curve"] == [p for p in plain[rec.eval_index].details["eval_curve"]
                                             if p[0] <= RUNG // 512]


def test_the_best_k_by_rung_fitness_are_promoted_and_outrank_the_pruned(runs):
    screened = runs["screened"]
    rung = [r.fitness if r.details["rung"] else r.details["rung_fitness"] for r in screened]
    assert {r.eval_index for r in screened if not r.details["rung"]} == set(RungScreen(RUNG, KEEP).promote(rung))
    promoted = [r.fitness for r in screened if not r.details["rung"]]
    pruned = [r.fitness for r in screened if r.details["rung"]]
    assert min(promoted) >= max(pruned)
    assert runs["told"] == [[r.fitness for r in screened]]  # the searcher was told what the store holds


def test_records_name_the_steps_trained_and_the_rung_protocol(runs):
    for rec in runs["screened"]:
        if rec.details["rung"]:
            assert rec.protocol == "ppo-short" and rec.params == {**STORED, "total_timesteps": RUNG}
            assert rec.details["train_steps"] == (RUNG // 512 + 1) * 512
        else:
            assert rec.protocol == "ppo-short" and rec.params == STORED
            assert rec.details["train_steps"] == (FULL // 512 + 1) * 512
    assert all("rung" not in r.details and "train_steps" not in r.details for r in runs["plain"])


def test_show_names_the_screen_and_counts_rung_values(runs):
    summary = read_summary(runs["root"] / "screened")
    assert summary.evaluations == POP  # the budget counts bodies
    assert summary.to_dict()["rung_screen"] == {"steps": RUNG, "keep": KEEP, "rung_values": POP - KEEP}
    line = summary.rung_line()
    assert line is not None and "2,048 steps" in line and f"best {KEEP}" in line
    assert f"{POP - KEEP} of the {POP}" in line
    assert read_summary(runs["root"] / "plain").rung_line() is None
    with RunStore.open(runs["root"] / "plain", readonly=True) as store:
        assert "rung_screen" not in store.config  # an unscreened run's configuration is as before


def test_a_run_stopped_among_its_rungs_resumes_exactly(runs, tmp_path, stop_after):
    out = tmp_path / "stopped"
    with pytest.raises(KeyboardInterrupt):
        start_run(_config({"steps": RUNG, "keep": KEEP}), out, executor=InlineExecutor(), progress=False,
                  observers=[stop_after(2)])
    assert [r.details["rung"] for r in _records(out)] == [True, True]
    count = _Count()
    resume_run(out, executor=InlineExecutor(), progress=False, observers=[count])
    assert (count.rung, count.full) == (POP - 2, KEEP)
    assert [(r.fitness, r.details["rung"]) for r in _records(out)] == [
        (r.fitness, r.details["rung"]) for r in runs["screened"]]


def test_a_run_stopped_mid_generation_resumes_exactly(runs, tmp_path):
    out = tmp_path / "stopped"
    with pytest.raises(KeyboardInterrupt):
        start_run(_config({"steps": RUNG, "keep": KEEP}), out, executor=InlineExecutor(), progress=False,
                  observers=[_StopAtPromotion()])
    before = _records(out)
    assert len(before) == POP and sum(not r.details["rung"] for r in before) == 1
    count = _Count()
    resume_run(out, executor=InlineExecutor(), progress=False, observers=[count])
    assert (count.rung, count.full) == (0, 1)  # only the second promoted body was left
    after = _records(out)
    expected = runs["screened"]
    assert [(r.fitness, r.protocol, r.params, r.details["rung"]) for r in after] == [
        (r.fitness, r.protocol, r.params, r.details["rung"]) for r in expected]


@pytest.mark.parametrize(("protocol", "params", "screen", "pop", "words"), [
    ("debug", {}, {"steps": 512, "keep": 1}, 4, "needs protocol"),
    ("paper-decay", {}, {"steps": 51200, "keep": 1}, 4, "lr_schedule"),
    ("ppo-short", {"lr_schedule": "linear-to-zero"}, {"steps": 51200, "keep": 1}, 4, "lr_schedule"),
    ("ppo-short", {}, {"steps": 51201, "keep": 1}, 4, "multiple of the rollout size"),
    ("ppo-short", {}, {"steps": 0, "keep": 1}, 4, "multiple of the rollout size"),
    ("ppo-short", {}, {"steps": 102400, "keep": 1}, 4, "below the full budget"),
    ("ppo-short", {}, {"steps": 512, "keep": 1}, 4, "first scheduled evaluation"),
    ("ppo-short", {}, {"steps": 51200, "keep": 0}, 4, "keep must be"),
    ("ppo-short", {}, {"steps": 51200, "keep": 4}, 4, "keep must be"),
    ("ppo-short", {}, {"steps": 51200}, 4, "exactly the keys"),
    ("ppo-short", {}, {"steps": 51200.0, "keep": 1}, 4, "must be an integer"),
])
def test_a_screen_that_cannot_be_exact_is_refused_in_one_line(protocol, params, screen, pop, words):
    full = make_protocol(protocol, params).params()
    with pytest.raises(RungScreenError, match=words) as err:
        RunConfig("Walker-v0", 5, "ga", 8, protocol, full, 0, pop, {}, screen)
    assert "\n" not in str(err.value)


def test_paper_with_its_default_schedule_may_be_screened():
    full = make_protocol("paper").params()
    assert check_rung_screen({"steps": 51200, "keep": 5}, "paper", full, 25) == RungScreen(51200, 5)
    assert check_rung_screen(None, "paper", full, 25) is None


def test_the_flag_and_the_experiment_key(tmp_path):
    assert parse_rung_flag("51200:5") == {"steps": 51200, "keep": 5}
    for bad in ("51200", "a:b", "51200:-1", ""):
        with pytest.raises(RungScreenError, match="R:K"):
            parse_rung_flag(bad)
    base = {"protocol": "ppo-short", "seeds": [0], "tasks": ["Walker-v0"], "sizes": [5],
            "variants": [{"name": "ga", "method": "ga"}], "pop_size": 4, "budgets": 8}
    spec = ExperimentSpec.from_dict({**base, "rung_screen": {"steps": 51200, "keep": 2}})
    assert spec.rung_screen == {"steps": 51200, "keep": 2}
    assert "rung_screen" not in ExperimentSpec.from_dict(base).to_dict()
    with pytest.raises(ExperimentError, match="keep must be"):
        ExperimentSpec.from_dict({**base, "rung_screen": {"steps": 51200, "keep": 9}})


def test_the_cli_flag_refuses_a_screen_that_cannot_be_exact(tmp_path, capsys):
    from autorobotist.cli.main import main

    code = main(["run", "--task", "Walker-v0", "--protocol", "ppo-short", "--rung-screen", "1000:1",
                 "--out", str(tmp_path / "r"), "--quiet", "--executor", "inline"])
    assert code == 2 and "multiple of the rollout size" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_the_cli_flag_runs_the_screen_and_show_names_it(runs, tmp_path, capsys):
    from autorobotist.cli.main import main

    out = tmp_path / "cli"
    code = main(["run", "--task", "Walker-v0", "--method", "ga", "--protocol", "ppo-short",
                 "--param", f"total_timesteps={FULL}", "--param", "eval_interval=1", "--budget", str(POP),
                 "--pop-size", str(POP), "--rung-screen", f"{RUNG}:{KEEP}", "--out", str(out), "--quiet",
                 "--executor", "inline"])
    assert code == 0
    assert [(r.fitness, r.details["rung"]) for r in _records(out)] == [
        (r.fitness, r.details["rung"]) for r in runs["screened"]]
    capsys.readouterr()
    assert main(["show", str(out)]) == 0
    shown = capsys.readouterr().out
    assert f"rung screen: every body trained to {RUNG:,} steps, the best {KEEP} of each generation" in shown
    assert f"{POP - KEEP} of the {POP} fitness values are rung values" in shown


def test_the_dry_run_prices_a_screened_experiment(tmp_path):
    from autorobotist.experiment.cost import eval_cost
    from autorobotist.experiment.plan import estimate, plan_experiment

    base = {"protocol": "paper", "seeds": [0], "tasks": ["Walker-v0"], "sizes": [5],
            "variants": [{"name": "ga", "method": "ga"}], "pop_size": 25, "budgets": 50}
    plain = ExperimentSpec.from_dict(base)
    screened = ExperimentSpec.from_dict({**base, "rung_screen": {"steps": 51200, "keep": 10}})
    full = eval_cost("paper", plain.params, "Walker-v0", 5)
    rung = eval_cost("ppo-short", {**plain.params, "total_timesteps": 51200}, "Walker-v0", 5)
    a = estimate(plain, plan_experiment(plain, tmp_path / "a"))
    b = estimate(screened, plan_experiment(screened, tmp_path / "b"))
    assert a.evaluations == b.evaluations == 50  # the budget counts bodies
    # the GA's generations: 25 bodies, then 17 and 8 new children (8 <= k: trained fully, no rung)
    ratio = ((25 + 17) * rung.seconds + (10 + 10 + 8) * full.seconds) / (50 * full.seconds)
    assert b.core_s == pytest.approx(a.core_s * ratio, rel=1e-3) and 0.6 < ratio < 0.7
    variants = [{"name": "auto", "method": "auto", "options": {"llm": "offline"}}]
    agent = ExperimentSpec.from_dict({**base, "variants": variants, "rung_screen": {"steps": 51200, "keep": 10}})
    c = estimate(agent, plan_experiment(agent, tmp_path / "d"))
    plain_agent = ExperimentSpec.from_dict({**base, "variants": variants})
    d = estimate(plain_agent, plan_experiment(plain_agent, tmp_path / "e"))
    ratio = (rung.seconds + 10 / 25 * full.seconds) / full.seconds  # the agent proposes 25 bodies per generation
    assert c.core_s == pytest.approx(d.core_s * ratio, rel=1e-3) and 0.4 < ratio < 0.6
    assert b.critical_s > a.critical_s  # each generation waits for its rungs, then its promoted bodies
    assert [p.config.rung_screen for p in plan_experiment(screened, tmp_path / "c")] == [{"steps": 51200, "keep": 10}]


def _screened_spec(**over) -> ExperimentSpec:
    return ExperimentSpec.from_dict({
        "name": "rs", "protocol": "ppo-short", "params": {"total_timesteps": FULL, "eval_interval": 1},
        "seeds": [0], "tasks": ["Walker-v0"], "sizes": [5], "variants": [{"name": "ga", "method": "ga"}],
        "pop_size": POP, "budgets": POP, "rung_screen": {"steps": RUNG, "keep": KEEP}, **over})


def test_an_experiment_on_the_pool_screens_as_a_direct_run_does_and_keeps_the_full_policies(runs, tmp_path):
    from autorobotist.experiment.runner import run_experiment

    res = run_experiment(_screened_spec(keep_policies="all"), tmp_path / "x", executor="pool", workers=2, log=None,
                         heartbeat_s=None)
    assert res.ok
    (p,) = res.final
    got = _records(p.path)
    assert [(r.body_hash, r.fitness, r.details["rung"], r.details["train_steps"]) for r in got] == [
        (r.body_hash, r.fitness, r.details["rung"], r.details["train_steps"]) for r in runs["screened"]]
    # a promoted body's kept controller is the one its full training earned: the unscreened run's, byte for byte
    plain = tmp_path / "plain-kept"
    start_run(_config(None), plain, executor=InlineExecutor(), progress=False, keep_policies="all")
    for r in got:
        kept = (p.path / "policies" / f"{r.body_hash}.npz").read_bytes()
        unscreened = (plain / "policies" / f"{r.body_hash}.npz").read_bytes()
        if not r.details["rung"]:
            assert kept == unscreened  # a pruned body keeps its rung's controller (the file exists, read above)


@pytest.mark.slow
def test_kill_9_among_the_rungs_then_resume_gives_the_screened_run(runs, tmp_path):
    """``kill -9`` of a screened ``autorobotist run`` (its whole process group) after its first rung results,
    then ``resume``: the same records as the screened run that was never interrupted."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "cut"
    args = ["run", "--task", "Walker-v0", "--method", "ga", "--protocol", "ppo-short",
            "--param", f"total_timesteps={FULL}", "--param", "eval_interval=1", "--budget", str(POP),
            "--pop-size", str(POP), "--rung-screen", f"{RUNG}:{KEEP}", "--workers", "1", "--no-cache", "--quiet"]
    proc = subprocess.Popen([sys.executable, "-m", "autorobotist", *args, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 600  # a guard against a hang only: the kill waits for a state
    while n_evals(out) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the run finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 2 <= n_evals(out) < POP, "killed among the rungs"
    res = subprocess.run([sys.executable, "-m", "autorobotist", "resume", str(out), "--workers", "1", "--no-cache",
                          "--quiet"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert [(r.body_hash, r.fitness, r.details["rung"], r.details["train_steps"]) for r in _records(out)] == [
        (r.body_hash, r.fitness, r.details["rung"], r.details["train_steps"]) for r in runs["screened"]]


@pytest.mark.slow
def test_an_experiment_on_a_ray_cluster_screens_as_a_direct_run_does(runs, tmp_path):
    """The rung and promotion evaluations go through the Ray executor (a cluster of this test's own): the
    same records as the in-process screened run."""
    pytest.importorskip("ray")
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "evaluation"))
    from ray_cluster_util import local_cluster

    from autorobotist.experiment.runner import run_experiment

    with local_cluster(head_cpus=2) as c:
        res = run_experiment(_screened_spec(), tmp_path / "x", executor="ray", ray_address=c.address, workers=2,
                             log=None, heartbeat_s=None)
    assert res.ok
    (p,) = res.final
    assert [(r.body_hash, r.fitness, r.details["rung"], r.details["train_steps"]) for r in _records(p.path)] == [
        (r.body_hash, r.fitness, r.details["rung"], r.details["train_steps"]) for r in runs["screened"]]


def test_retry_failed_re_evaluates_a_promoted_body_whose_full_training_failed(runs, tmp_path, monkeypatch):
    from autorobotist.evaluation.protocols.ppo import ShortPPOProtocol

    target = next(r.body_hash for r in runs["screened"] if not r.details["rung"])
    real = ShortPPOProtocol.evaluate

    def failing(self, body, task, size, seed):
        if body.hash == target and self.config.total_timesteps == FULL:
            raise RuntimeError("injected failure of the full training")
        return real(self, body, task, size, seed)

    class _StopAfterGeneration(Observer):
        def on_generation(self, generation, searcher, evaluated) -> None:
            raise KeyboardInterrupt

    out = tmp_path / "failed"
    cfg = RunConfig("Walker-v0", 5, "ga", 2 * POP, "ppo-short", dict(PARAMS), 0, POP, {}, {"steps": RUNG, "keep": KEEP})
    monkeypatch.setattr(ShortPPOProtocol, "evaluate", failing)
    with pytest.raises(KeyboardInterrupt):
        start_run(cfg, out, executor=InlineExecutor(), progress=False, observers=[_StopAfterGeneration()])
    monkeypatch.setattr(ShortPPOProtocol, "evaluate", real)
    failed = [r for r in _records(out) if r.fitness is None]
    assert [(r.body_hash, r.details.get("rung")) for r in failed] == [(target, False)]
    count = _Count()
    resume_run(out, executor=InlineExecutor(), progress=False, observers=[count], retry_failed=True)
    recs = _records(out)
    first = [r for r in recs if r.generation == 0]
    assert [(r.body_hash, r.fitness, r.details["rung"]) for r in first] == [
        (r.body_hash, r.fitness, r.details["rung"]) for r in runs["screened"]]
    later = [r for r in recs if r.generation > 0]
    # the GA's later generations hold only its new children, here KEEP of them: all promoted, so no rung
    assert len(later) == POP and all(len([r for r in later if r.generation == g]) <= KEEP for g in (1, 2))
    assert all(not r.details["rung"] and r.details["train_steps"] == (FULL // 512 + 1) * 512
               and r.details["rung_fitness"] is None
               for r in later)
    assert (count.rung, count.full) == (1 + len(later), 1)  # the failed body's rung and full training again
    from autorobotist.design import Body
    from autorobotist.evaluation import evaluate
    from autorobotist.evaluation.types import EvalJob

    direct = evaluate([EvalJob(Body.from_list(later[0].body), "Walker-v0", 5, "ppo-short", PARAMS, 0)],
                      InlineExecutor())
    assert direct[0].fitness == later[0].fitness  # its fitness is the unscreened protocol's, bit for bit


def test_an_auto_run_under_the_screen_tells_its_searcher_rung_and_full_values(tmp_path):
    told = _Told()
    cfg = RunConfig("Walker-v0", 5, "auto", POP, "ppo-short", dict(PARAMS), 0, POP, {"llm": "offline", "path_a": 2},
                    {"steps": RUNG, "keep": KEEP})
    start_run(cfg, tmp_path / "auto", executor=InlineExecutor(), progress=False, observers=[told])
    recs = _records(tmp_path / "auto")
    assert len(recs) == POP and sum(not r.details["rung"] for r in recs) == KEEP
    assert told.told == [[r.fitness for r in recs]]  # pruned: rung values; promoted: full values
    for r in recs:
        if not r.details["rung"]:
            assert r.fitness >= r.details["rung_fitness"]  # fitness is the best evaluation so far
            assert r.fitness >= max(x.fitness for x in recs if x.details["rung"])
