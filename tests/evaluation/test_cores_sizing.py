"""Executors size themselves in cores: workers × cores per evaluation against the machine's CPUs, said in one
line when it does not fit, and a protocol that uses one core says so (``evaluation/engine.py``,
``evaluation/ray_executor.py``, ``cli/commands_eval.py``)."""

from __future__ import annotations

import json
import os

import pytest

from autorobotist.design.samples import sample
from autorobotist.evaluation import EvalJob, InlineExecutor, PoolExecutor
from autorobotist.evaluation.engine import oversubscription_note, single_core_note
from autorobotist.evaluation.protocols import MULTI_CORE, make_protocol


def _job(protocol: str, params: dict | None = None) -> EvalJob:
    proto = make_protocol(protocol, params)
    return EvalJob(sample("biped"), "Walker-v0", 5, proto.name, proto.params(), 0)


def test_the_pool_counts_cores_and_says_so_when_they_do_not_fit(monkeypatch, capsys):
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    assert PoolExecutor(workers=1, cores_per_eval=2).workers == 1
    assert PoolExecutor(cores_per_eval=2).workers == 1  # the default: all cores / cores per evaluation
    assert capsys.readouterr().err == ""
    PoolExecutor(workers=2, cores_per_eval=2)
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["WARNING: 2 workers × 2 cores per evaluation = 4 cores, more than this machine's 2 CPUs: "
                   "the evaluations share the cores (slower; the same results)"]
    PoolExecutor(cores_per_eval=3)  # one evaluation alone needs more than the machine has
    assert "1 worker × 3 cores per evaluation = 3 cores, more than this machine's 2 CPUs" in capsys.readouterr().err
    assert oversubscription_note(4, 1, cpus=4) is None and oversubscription_note(5, 1, cpus=4) is not None


def test_a_protocol_that_uses_one_core_says_so_once(capsys):
    assert set(MULTI_CORE) == {"ppo-short", "paper", "paper-decay"}
    debug = _job("debug")
    ex = InlineExecutor(cores_per_eval=2)
    first = [r for _, r in ex.run([debug])]
    second = [r for _, r in ex.run([debug])]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("WARNING: protocol 'debug' evaluates on one core: with 2 cores per "
                                               "evaluation, 1 of each evaluation's cores stay idle")
    assert first[0].fitness == second[0].fitness == next(InlineExecutor().run([debug]))[1].fitness
    assert capsys.readouterr().err == ""  # one core per evaluation: nothing to say
    ppo = _job("ppo-short", {"total_timesteps": 512})
    assert single_core_note([ppo], 2, 1) is None and single_core_note([debug], 1, 1) is None
    assert single_core_note([_job("open-loop")], 4, 2, cpus=8) == (
        "WARNING: protocol 'open-loop' evaluates on one core: with 4 cores per evaluation, 3 of each evaluation's "
        "cores stay idle (2 at once on 8 CPUs, where 1 core per evaluation runs up to 8)")


class _FakeRay:
    def __init__(self) -> None:
        self.kwargs: dict = {}

    def init(self, **kwargs) -> None:
        self.kwargs = kwargs


@pytest.mark.parametrize(("workers", "cores", "cpus"), [(1, 2, 2), (2, 1, 2), (3, 2, 6), (None, 2, None)])
def test_a_local_ray_runtime_has_workers_times_cores_cpus(monkeypatch, workers, cores, cpus):
    """``--workers 1 --cores-per-eval 2`` gets a 2-CPU runtime (one 2-core slot), not a 1-CPU one that
    cannot place a 2-CPU task; no ``--workers``: every CPU of the machine."""
    from autorobotist.evaluation.ray_executor import RayExecutor

    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    monkeypatch.setenv("RAY_worker_niceness", "0")
    logged: list[str] = []
    ex = object.__new__(RayExecutor)
    ex.cpus_per_task, ex.cores_per_eval, ex.log = float(cores), cores, logged.append
    fake = _FakeRay()
    ex._init(fake, None, workers, None, 1.0)
    assert fake.kwargs["num_cpus"] == cpus and fake.kwargs["address"] == "local"
    assert logged == []


def test_a_local_ray_runtime_larger_than_the_machine_is_a_warning(monkeypatch):
    from autorobotist.evaluation.ray_executor import RayExecutor

    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.setenv("RAY_worker_niceness", "0")
    logged: list[str] = []
    ex = object.__new__(RayExecutor)
    ex.cpus_per_task, ex.cores_per_eval, ex.log = 2.0, 2, logged.append
    ex._init(_FakeRay(), None, 2, None, 1.0)
    assert logged == ["WARNING: 2 workers × 2 cores per evaluation = 4 cores, more than this machine's 2 CPUs: "
                      "the evaluations share the cores (slower; the same results)"]


def test_evaluate_takes_cores_per_eval(tmp_path, capsys):
    from autorobotist.cli.main import main

    body = tmp_path / "biped.json"
    sample("biped").save(body)
    base = ["evaluate", "--task", "Walker-v0", "--body", str(body), "--protocol", "debug", "--no-cache", "--json"]
    fitness = {}
    for cores in ("1", "2"):
        assert main([*base, "--inline", "--cores-per-eval", cores]) == 0
        out = capsys.readouterr()
        fitness[cores] = json.loads(out.out)["fitness"]
        assert ("evaluates on one core" in out.err) == (cores == "2")
    assert fitness["1"] == fitness["2"]
    for bad in ("0", "-1", "300"):
        assert main([*base, "--cores-per-eval", bad]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--cores-per-eval" in err
