"""The experiment key ``confirm``: validated, priced by the dry-run, run after each search run, shown in the
tables and ``runs.csv`` beside the maximal fitness."""

import csv
import sqlite3

import pytest

from autorobotist.experiment import ExperimentError, ExperimentSpec, plan_experiment, run_experiment
from autorobotist.experiment.cost import eval_cost
from autorobotist.experiment.plan import describe_plan, estimate
from autorobotist.run.confirm import confirm_seeds
from autorobotist.store import RunStore
from autorobotist.store.confirm import confirmations

BASE = {"name": "c", "protocol": "debug", "seeds": [0, 1], "budgets": 20, "tasks": ["Walker-v0"],
        "variants": [{"name": "ga", "method": "ga"}, {"name": "auto", "method": "auto", "options": {"llm": "offline"}}],
        "table": "table1"}


def spec_of(**over) -> ExperimentSpec:
    return ExperimentSpec.from_dict({**BASE, **over})


def rows(path):
    return list(csv.DictReader(path.read_text().splitlines()))


def search_rows(run):
    con = sqlite3.connect(f"file:{run / 'run.sqlite'}?mode=ro", uri=True)
    out = con.execute("SELECT eval_index, body_hash, fitness FROM evaluations ORDER BY eval_index").fetchall()
    con.close()
    return out


def test_the_confirm_key_is_checked():
    assert spec_of().confirm is None and spec_of(confirm=False).confirm is None
    assert (spec_of(confirm=True).confirm.top, spec_of(confirm=True).confirm.seeds) == (5, 2)
    c = spec_of(confirm={"top": 3}).confirm
    assert (c.top, c.seeds, c.evaluations) == (3, 2, 6)
    for bad, message in (({"top": 0}, "confirm top must be an integer >= 1, got 0"),
                         ({"seeds": 1.5}, "confirm seeds must be an integer >= 1, got 1.5"),
                         ({"tops": 2}, "unknown confirm key(s) ['tops']"), (7, "confirm must be a mapping")):
        with pytest.raises(ExperimentError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
            spec_of(confirm=bad)


def test_dry_run_prices_top_times_seeds_evaluations_per_search_run(tmp_path):
    spec = spec_of(confirm={"top": 3, "seeds": 2}, params={"delay_s": 0.5})
    plan = plan_experiment(spec, tmp_path / "c")
    est = estimate(spec, plan)
    unconfirmed = spec_of(params={"delay_s": 0.5})
    plain = estimate(unconfirmed, plan_experiment(unconfirmed, tmp_path / "c"))
    cost = eval_cost("debug", spec.params, "Walker-v0", 5).seconds
    assert cost > 0
    assert est.confirm_evaluations == est.confirm_todo == 4 * 6
    assert est.evaluations == plain.evaluations + 24 == 4 * 20 + 24
    assert est.core_s == pytest.approx(plain.core_s + 24 * cost)
    assert est.confirm_core_s_todo == pytest.approx(24 * cost)
    assert est.critical_s > plain.critical_s  # the confirm batch waits for its slowest body after the search
    text = describe_plan(spec, plan, tmp_path / "c")
    assert "confirm: top 3 distinct bodies x 2 fresh seeds = 6 evaluations per search run" in text
    assert "24 in all, 24 to do" in text


def test_experiment_confirms_each_run_and_tables_show_it_beside_max_fitness(tmp_path):
    out = tmp_path / "c"
    plain = run_experiment(spec_of(), out, executor="inline", log=None, heartbeat_s=None)
    assert plain.ok
    table = (out / "table1.md").read_text()
    assert "confirmed" not in table  # no confirm asked, none stored: the table is as before
    assert {r["confirmed_fitness"] for r in rows(out / "runs.csv")} == {""}
    before = {p.key: search_rows(p.path) for p in plain.final}

    spec = spec_of(confirm={"top": 3, "seeds": 2})
    plan = plan_experiment(spec, out)
    assert all(p.state == "done" and p.confirm_todo == 6 for p in plan)
    assert estimate(spec, plan).evaluations_todo == 24
    res = run_experiment(spec, out, executor="inline", log=None, heartbeat_s=None)
    assert res.ok and {o.status for o in res.outcomes.values()} == {"done"} and len(res.outcomes) == 4
    for p in res.final:
        assert search_rows(p.path) == before[p.key]  # confirming never touches the search
        with RunStore.open(p.path, readonly=True) as store:
            got = confirmations(store)
        assert len(got) == 6 and {c.seed for c in got} == set(confirm_seeds(p.seed, 2))
    assert all(p.confirm_todo == 0 for p in plan_experiment(spec, out))

    by_run = {r["run"]: r for r in rows(out / "runs.csv")}
    for p in res.final:
        r = by_run[p.key]
        with RunStore.open(p.path, readonly=True) as store:
            mine = [c.fitness for c in confirmations(store) if c.rank == 1]
        assert float(r["confirmed_fitness"]) == pytest.approx(sum(mine) / 2, abs=1e-6)
        assert float(r["confirmed_min"]) == pytest.approx(min(mine)) and r["confirm_seeds"] == "2"
        assert r["best_confirmed_hash"] and float(r["best_confirmed_fitness"]) >= float(r["confirmed_fitness"])
    table = (out / "table1.md").read_text()
    head = next(ln for ln in table.splitlines() if ln.startswith("| Task"))
    assert "GA (confirmed, mean over 2 fresh seeds)" in head
    assert "Auto-Robotist (confirmed, mean over 2 fresh seeds)" in head
    assert "Confirmed fitness (mean over 2 fresh seeds)" in table
    t_csv = rows(out / "table1.csv")[0]
    ga = [float(by_run[p.key]["confirmed_fitness"]) for p in res.final if p.variant.name == "ga"]
    assert float(t_csv["ga_confirmed"]) == pytest.approx(sum(ga) / 2, abs=1e-6) and t_csv["ga_confirmed_n"] == "2"


def test_an_unconfirmed_seed_says_not_confirmed(tmp_path):
    from autorobotist.experiment.tables import RunResult, build_table

    fit = [0.1 * i for i in range(20)]
    res = {("Walker-v0", 5, v, 0): RunResult(f"k{v}", "Walker-v0", 5, v, 0, "finished", fit, 20)
           for v in ("ga", "auto")}
    table = build_table(spec_of(seeds=[0], confirm=True), res).markdown()
    assert "GA (confirmed, mean over 2 fresh seeds)" in table
    assert table.count("not confirmed") == 2


def test_a_new_experiment_confirms_each_run_right_after_its_search_on_the_shared_pool(tmp_path):
    out = tmp_path / "p"
    spec = spec_of(seeds=[3], confirm={"top": 2, "seeds": 3})
    res = run_experiment(spec, out, executor="pool", workers=2, log=None, heartbeat_s=None)
    assert res.ok and {o.status for o in res.outcomes.values()} == {"done"}
    for p in res.final:
        with RunStore.open(p.path, readonly=True) as store:
            got = confirmations(store)
            ranked = sorted({r.body_hash: r.fitness for r in store.evaluations()}.items(), key=lambda t: -t[1])
        assert len(got) == 6 and {c.seed for c in got} == set(confirm_seeds(3, 3))
        assert {c.body_hash for c in got if c.rank == 1} == {ranked[0][0]}
    assert all(r["confirm_seeds"] == "3" and r["confirmed_fitness"] for r in rows(out / "runs.csv"))
    assert "(confirmed, mean over 3 fresh seeds)" in (out / "table1.md").read_text()


def test_a_failed_confirm_evaluation_makes_the_experiment_not_ok_until_a_rerun_confirms_it(tmp_path, monkeypatch):
    import dataclasses

    import autorobotist.run.confirm as confirm_module

    real = confirm_module.evaluate_iter

    def first_fails(jobs, executor, cache=None):
        for k, result in real(jobs, executor, cache):
            yield k, (dataclasses.replace(result, fitness=None, error="injected failure") if k == 0 else result)

    out = tmp_path / "f"
    spec = spec_of(seeds=[0], confirm={"top": 2, "seeds": 1})
    monkeypatch.setattr(confirm_module, "evaluate_iter", first_fails)
    res = run_experiment(spec, out, executor="inline", log=None, heartbeat_s=None)
    assert all(p.state == "done" for p in res.final)  # the searches finished ...
    assert [p.confirm_todo for p in res.final] == [1, 1]  # ... but one confirm evaluation of each failed
    assert not res.ok and {o.status for o in res.outcomes.values()} == {"failed"}
    monkeypatch.setattr(confirm_module, "evaluate_iter", real)
    again = run_experiment(spec, out, executor="inline", log=None, heartbeat_s=None)
    assert again.ok and len(again.outcomes) == 2  # only the two confirms ran again
    assert all(p.confirm_todo == 0 for p in again.final)
