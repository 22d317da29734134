"""The run store: records, schema versions, exports, and exact resume."""

import json
import sqlite3

import pytest

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.run.runner import RunConfig, resume_run, start_run
from autorobotist.store import RunStore, StoreError


def cfg(budget=60, seed=0, **params):
    p = make_protocol("debug", params)
    return RunConfig("Walker-v0", 5, "ga", budget, "debug", p.params(), seed)


def test_run_records_every_evaluation(tmp_path):
    out = start_run(cfg(), tmp_path / "r", executor=InlineExecutor(), progress=False)
    assert out.reason == "finished" and out.evaluations == 60
    with RunStore.open(tmp_path / "r") as s:
        recs = s.evaluations()
        assert [r.eval_index for r in recs] == list(range(60))
        assert len({r.body_hash for r in recs}) == 60
        assert all(r.protocol == "debug" and r.seed == 0 and r.fitness is not None for r in recs)
        assert recs[0].origin == "init" and recs[-1].origin == "mutation"
        assert all(r.parent for r in recs[25:])
        assert s.status == "finished"
        gens = s.generations()
        assert len(gens) == 3 and gens[-1]["best_fitness"] == max(r.fitness for r in recs)
    assert json.loads((tmp_path / "r" / "config.json").read_text())["budget"] == 60


def test_create_refuses_existing_run(tmp_path):
    start_run(cfg(budget=25), tmp_path / "r", executor=InlineExecutor(), progress=False)
    with pytest.raises(FileExistsError, match="resume"):
        start_run(cfg(budget=25), tmp_path / "r", executor=InlineExecutor(), progress=False)


def test_schema_version_checks(tmp_path):
    start_run(cfg(budget=25), tmp_path / "r", executor=InlineExecutor(), progress=False)
    db = sqlite3.connect(tmp_path / "r" / "run.sqlite")
    db.execute("UPDATE meta SET value='99' WHERE key='schema_version'")
    db.commit()
    db.close()
    with pytest.raises(StoreError, match="newer autorobotist"):
        RunStore.open(tmp_path / "r")
    with pytest.raises(StoreError, match="not a run folder"):
        RunStore.open(tmp_path / "nothing")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "run.sqlite").write_bytes(b"garbage" * 100)
    with pytest.raises(StoreError, match="cannot be read"):
        RunStore.open(tmp_path / "junk")


@pytest.mark.parametrize("stop_at", [1, 25, 31, 59])
def test_interrupted_then_resumed_equals_uninterrupted(tmp_path, stop_at, stop_after):
    full = start_run(cfg(budget=70, seed=3), tmp_path / "full", executor=InlineExecutor(), progress=False)
    with pytest.raises(KeyboardInterrupt):
        start_run(cfg(budget=70, seed=3), tmp_path / "cut", executor=InlineExecutor(), progress=False,
                  observers=[stop_after(stop_at)])
    with RunStore.open(tmp_path / "cut") as s:
        assert s.n_evaluations() == stop_at  # nothing completed is lost
    res = resume_run(tmp_path / "cut", executor=InlineExecutor(), progress=False)
    assert res.reason == "finished" and res.best_fitness == full.best_fitness
    with RunStore.open(tmp_path / "full") as a, RunStore.open(tmp_path / "cut") as b:
        ra = [(r.eval_index, r.body_hash, r.fitness, r.parent) for r in a.evaluations()]
        rb = [(r.eval_index, r.body_hash, r.fitness, r.parent) for r in b.evaluations()]
        assert ra == rb
        assert a.last_generation()["searcher_state"] == b.last_generation()["searcher_state"]


def test_resume_finished_run_is_noop(tmp_path):
    start_run(cfg(budget=25), tmp_path / "r", executor=InlineExecutor(), progress=False)
    assert resume_run(tmp_path / "r", executor=InlineExecutor(), progress=False).reason == "already finished"


def test_failed_evaluations_are_recorded_with_error(tmp_path):
    p = make_protocol("debug", {"fail": "raise", "fail_prefix": "a"})
    c = RunConfig("Walker-v0", 5, "ga", 40, "debug", p.params(), 0)
    start_run(c, tmp_path / "r", executor=InlineExecutor(), progress=False)
    with RunStore.open(tmp_path / "r") as s:
        recs = s.evaluations()
    failed = [r for r in recs if r.body_hash.startswith("a")]
    assert failed and all(r.fitness is None and "requested failure" in r.error for r in failed)
    assert len(recs) == 40


def test_inconsistent_store_is_detected(tmp_path, stop_after):
    with pytest.raises(KeyboardInterrupt):
        start_run(cfg(budget=50), tmp_path / "r", executor=InlineExecutor(), progress=False,
                  observers=[stop_after(30)])
    db = sqlite3.connect(tmp_path / "r" / "run.sqlite")
    db.execute("UPDATE evaluations SET body_hash='deadbeef' WHERE eval_index=27")
    db.commit()
    db.close()
    with pytest.raises(StoreError, match="inconsistent"):
        resume_run(tmp_path / "r", executor=InlineExecutor(), progress=False)
