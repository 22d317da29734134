"""The GA baseline: survivor schedule, dedupe, budget counting, state round-trip."""

import math

import numpy as np
import pytest

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.run.loop import EvalSettings, SearchLoop
from autorobotist.search.base import Evaluated
from autorobotist.search.ga import GAConfig, GeneticAlgorithm, generation_sizes, survivor_count


def test_survivor_schedule_matches_evogym():
    # pct = (B - e - 1) / (B - 1) * 0.6 ; survivors = max(2, ceil(pop * pct))
    for budget in (50, 250, 1000):
        for e in (25, 100, 200, budget - 1, budget):
            pct = max(0.0, (budget - e - 1) / (budget - 1) * 0.6)
            assert survivor_count(25, e, budget) == max(2, math.ceil(25 * pct))
    assert survivor_count(25, 25, 250) == 14  # ceil(25 * 224/249 * 0.6) = ceil(13.49)
    assert survivor_count(25, 249, 250) == 2


def fake_fitness(body):
    c = body.counts()
    return float(c["h_act"] + 0.5 * c["v_act"] - 0.1 * c["empty"])


def drive(ga, n_gens=100):
    idx = 0
    gens = []
    while not ga.done and n_gens:
        batch = ga.ask()
        gens.append(batch)
        ga.tell([Evaluated(c, fake_fitness(c.body), None, idx + i) for i, c in enumerate(batch)])
        idx += len(batch)
        n_gens -= 1
    return gens


def test_budget_counts_unique_bodies_and_no_duplicates():
    ga = GeneticAlgorithm(GAConfig(size=5), 130, np.random.default_rng(0))
    gens = drive(ga)
    bodies = [c.body.hash for g in gens for c in g]
    assert len(bodies) == 130 == ga.evaluations
    assert len(set(bodies)) == 130
    assert len(gens[0]) == 25 and all(c.origin == "init" for c in gens[0])
    # every child's parent is a survivor of the previous generation
    assert all(c.parent is not None and c.origin == "mutation" for g in gens[1:] for c in g)
    # generation sizes: pop_size - survivors, and the last one is cut to the budget
    evals = 25
    for g in gens[1:-1]:
        assert len(g) == 25 - survivor_count(25, evals, 130)
        evals += len(g)
    assert ask_after_done(ga) == []


@pytest.mark.parametrize(("pop", "budget", "survival"), [(25, 130, 0.6), (25, 500, 0.6), (10, 57, 0.3), (4, 4, 0.6)])
def test_generation_sizes_are_the_sizes_a_run_asks_for(pop, budget, survival):
    ga = GeneticAlgorithm(GAConfig(size=5, pop_size=pop, max_survival=survival), budget, np.random.default_rng(1))
    assert [len(g) for g in drive(ga, 1000)] == generation_sizes(pop, budget, survival)
    assert sum(generation_sizes(pop, budget, survival)) == budget


def ask_after_done(ga):
    return ga.ask()


def test_survivors_keep_fitness_and_are_best():
    ga = GeneticAlgorithm(GAConfig(size=5), 200, np.random.default_rng(1))
    drive(ga, n_gens=2)
    pop = ga.population()
    fits = [r["fitness"] for r in pop]
    assert fits == sorted(fits, reverse=True)
    assert all(r["fitness"] == fake_fitness(__import__("autorobotist").design.Body.from_list(r["body"]))
               for r in pop)


def test_failed_evaluations_count_but_never_survive():
    ga = GeneticAlgorithm(GAConfig(size=5), 100, np.random.default_rng(2))
    batch = ga.ask()
    ga.tell([Evaluated(c, None if i % 2 else 1.0 + i, "boom" if i % 2 else None, i) for i, c in enumerate(batch)])
    assert ga.evaluations == 25
    assert all(r["fitness"] is not None for r in ga.population())


def test_state_roundtrip_is_exact():
    a = GeneticAlgorithm(GAConfig(size=5), 150, np.random.default_rng(3))
    drive(a, n_gens=2)
    state = a.state_dict()
    b = GeneticAlgorithm(GAConfig(size=5), 150, np.random.default_rng(99))
    b.load_state_dict(__import__("json").loads(__import__("json").dumps(state)))
    ga_rest = drive(a)
    gb_rest = drive(b)
    assert [[c.body.hash for c in g] for g in ga_rest] == [[c.body.hash for c in g] for g in gb_rest]


def test_stall_widens_then_stops_with_message():
    from autorobotist.design import Body
    from autorobotist.search.base import SearchExhausted

    # a 1x1 body space has exactly two feasible bodies (3 and 4): the GA must stop, not loop forever
    ga = GeneticAlgorithm(GAConfig(size=1, pop_size=4, stall_limit=20), 10, np.random.default_rng(0))
    ga.pop = [{"body": [[3]], "hash": Body(np.array([[3]])).hash, "fitness": 1.0, "parent": None,
               "origin": "init", "eval_index": 0}]
    ga.seen = {Body(np.array([[3]])).hash, Body(np.array([[4]])).hash}
    ga.evaluations = 2
    with pytest.raises(SearchExhausted, match="stalled"):
        ga.ask()
    assert ga.widenings >= 1 and ga.rate == 0.5


def test_loop_with_debug_protocol_is_deterministic():
    proto = make_protocol("debug")
    settings = EvalSettings("Walker-v0", 5, "debug", proto.params(), 0)

    def run():
        ga = GeneticAlgorithm(GAConfig(size=5), 80, np.random.default_rng(5))
        SearchLoop(ga, settings, InlineExecutor()).run()
        return ga.state_dict()

    assert run() == run()
