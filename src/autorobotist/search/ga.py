"""The EvoGym genetic-algorithm baseline (examples/ga of EvoGym 2.0.0), as an ask/tell searcher.

Faithful to upstream:
- an initial population of ``pop_size`` random feasible bodies (EvoGym's ``sample_robot`` distribution);
- survivors: ``pct = (B - e - 1) / (B - 1) * 0.6`` with ``e`` the evaluations counted so far (the
  current generation included, as upstream counts a body when it is created), survivors =
  ``max(2, ceil(pop_size * pct))``, the best by fitness;
- children: one survivor drawn uniformly, mutated (each voxel redrawn with probability 0.1 from
  empty:rigid:soft:H:V = 3:1:1:1:1, rejected until feasible, 50 attempts); no crossover;
- every body ever evaluated is remembered by hash and never proposed again; survivors keep their
  fitness and are not re-evaluated; the budget counts unique evaluated bodies.

Differences, documented:
- upstream mutates its child in place across rejected attempts; we redraw from the parent each
  attempt (the same per-attempt distribution, without drift).
- upstream loops forever when every child is a duplicate.  We count consecutive failed child
  draws; after ``stall_limit`` of them the mutation rate is doubled (up to 0.5, the widening is
  recorded in the state), and if no new body is found even then, :class:`SearchExhausted` says so.
- a failed evaluation (crash, timeout) counts toward the budget but never survives.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from autorobotist.design.body import Body
from autorobotist.design.ops import MAX_ATTEMPTS, MUTATION_RATE, MutationFailed, mutate, sample_new_body
from autorobotist.search.base import Candidate, Evaluated, Searcher, SearchExhausted, restore_rng, rng_state


@dataclass
class GAConfig:
    size: int = 5
    """Grid side n of the bodies."""
    pop_size: int = 25
    """Population size (EvoGym default 25)."""
    mutation_rate: float = MUTATION_RATE
    """Per-voxel redraw probability."""
    max_attempts: int = MAX_ATTEMPTS
    """Attempts per mutation before it is abandoned (EvoGym: 50)."""
    max_survival: float = 0.6
    """Survivor fraction at the start of the run; falls linearly to 0."""
    stall_limit: int = 1000
    """Consecutive failed child draws before the mutation rate is widened."""


def survivor_count(pop_size: int, evals_done: int, budget: int, max_survival: float = 0.6) -> int:
    """EvoGym's survivor schedule: ``max(2, ceil(pop_size * pct))``, pct from 0.6 down to 0."""
    pct = (budget - evals_done - 1) / (budget - 1) * max_survival if budget > 1 else 0.0
    pct = min(max(pct, 0.0), max_survival)
    return max(2, math.ceil(pop_size * pct))


def generation_sizes(pop_size: int, budget: int, max_survival: float = 0.6) -> list[int]:
    """Bodies per generation of a GA run whose evaluations all succeed, shape (G,): ``min(pop_size, budget)``,
    then each generation's new children (``pop_size`` minus the survivors of :func:`survivor_count`) until the
    budget is spent."""
    sizes: list[int] = []
    done = kept = 0
    while done < budget:
        n = min((pop_size - kept) if sizes else pop_size, budget - done)
        sizes.append(n)
        done += n
        kept = min(survivor_count(pop_size, done, budget, max_survival), kept + n)
    return sizes


class GeneticAlgorithm(Searcher):
    """EvoGym's GA. ``population`` rows: body, hash, fitness, parent, origin, eval_index."""

    name = "ga"

    def __init__(self, config: GAConfig, budget: int, rng: np.random.Generator):
        super().__init__(budget)
        self.config = config
        self.rng = rng
        self.seen: set[str] = set()
        self.pop: list[dict[str, Any]] = []
        self.rate = config.mutation_rate
        self.widenings = 0

    # ----- ask / tell ---------------------------------------------------------------------
    def _remaining(self) -> int:
        return self.budget - self.evaluations

    def ask(self) -> list[Candidate]:
        if self.done:
            return []
        if not self.pop:
            return self._initial()
        n_children = min(self.config.pop_size - len(self.pop), self._remaining())
        return self._children(n_children)

    def _initial(self) -> list[Candidate]:
        out: list[Candidate] = []
        n = min(self.config.pop_size, self._remaining())
        while len(out) < n:
            out.append(Candidate(sample_new_body(self.config.size, self.rng, self.seen), None, "init"))
        return out

    def _children(self, n: int) -> list[Candidate]:
        out: list[Candidate] = []
        stalls = 0
        while len(out) < n:
            parent = self.pop[int(self.rng.integers(len(self.pop)))]
            pbody = Body.from_list(parent["body"])
            try:
                child = mutate(pbody, self.rng, self.rate, self.config.max_attempts, exclude=self.seen)
            except MutationFailed:
                child = None
            if child is None:
                stalls += 1
                if stalls >= self.config.stall_limit:
                    if self.rate >= 0.5:
                        raise SearchExhausted(
                            f"GA stalled: {stalls} consecutive child draws gave no new feasible body "
                            f"even at mutation rate {self.rate:g}; {len(self.seen)} bodies seen"
                        )
                    self.rate = min(0.5, self.rate * 2)
                    self.widenings += 1
                    stalls = 0
                continue
            stalls = 0
            self.seen.add(child.hash)
            out.append(Candidate(child, parent["hash"], "mutation", {"mutation_rate": self.rate}))
        return out

    def tell(self, results: list[Evaluated]) -> None:
        for r in results:
            self.seen.add(r.candidate.body.hash)
        self.evaluations += len(results)
        rows = [
            {
                "body": r.candidate.body.to_list(), "hash": r.candidate.body.hash, "fitness": r.fitness,
                "parent": r.candidate.parent, "origin": r.candidate.origin, "eval_index": r.eval_index,
            }
            for r in results
            if r.ok
        ]
        pool = self.pop + rows
        # sort by fitness, best first; ties keep the earlier evaluation first (stable sort)
        pool.sort(key=lambda row: -row["fitness"])
        k = survivor_count(self.config.pop_size, self.evaluations, self.budget, self.config.max_survival)
        self.pop = pool[:k] if not self.done else pool[: self.config.pop_size]
        self.generation += 1

    def population(self) -> list[dict[str, Any]]:
        return [dict(row) for row in self.pop]

    # ----- state ---------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "name": self.name, "config": asdict(self.config), "budget": self.budget,
            "evaluations": self.evaluations, "generation": self.generation, "rng": rng_state(self.rng),
            "seen": sorted(self.seen), "pop": self.pop, "rate": self.rate, "widenings": self.widenings,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("name") != self.name:
            raise ValueError(f"state is for searcher {state.get('name')!r}, not {self.name!r}")
        self.config = GAConfig(**state["config"])
        self.budget = int(state["budget"])
        self.evaluations = int(state["evaluations"])
        self.generation = int(state["generation"])
        self.rng = restore_rng(state["rng"])
        self.seen = set(state["seen"])
        self.pop = [dict(r) for r in state["pop"]]
        self.rate = float(state["rate"])
        self.widenings = int(state["widenings"])
