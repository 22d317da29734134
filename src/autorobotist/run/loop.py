"""The search loop: ask → evaluate → tell, with observers for persistence, logging and progress.

The loop owns no persistence itself (EvoTorch style): the run store, the progress bar and the
library snapshots are observers.  ``eval_index`` is the position of a body in the run's proposal
order (generation by generation, batch position within a generation), so it is the same however
many workers evaluate and in whatever order they finish.

A run with a rung screen (:attr:`EvalSettings.rung`) evaluates each generation in two phases: every
body's rung job, then the full job of the best ``keep`` of them (:meth:`SearchLoop._screen`); observers
get the rung results as :meth:`Observer.on_result` and the promoted bodies' full results as
:meth:`Observer.on_promoted`, and a body keeps its ``eval_index`` through both.  A generation of at most
``keep`` bodies (the GA's later generations hold only the new children) has every body promoted, so it
gets the full job only, as an unscreened generation does (its records say ``rung: false`` with no rung value).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from autorobotist.evaluation.cache import EvalCache
from autorobotist.evaluation.engine import Executor, evaluate_iter
from autorobotist.evaluation.types import EvalJob, EvalResult
from autorobotist.run.rung import RUNG_PROTOCOL, RungScreen
from autorobotist.search.base import Candidate, Evaluated, Searcher


@dataclass(frozen=True)
class EvalSettings:
    """How every body of a run is evaluated."""

    task: str
    size: int
    protocol: str
    params: dict[str, Any]
    seed: int = 0
    rung: RungScreen | None = None
    """The run's rung screen (:mod:`autorobotist.run.rung`; None: every body gets the full protocol)."""

    def job(self, c: Candidate, tag: str = "") -> EvalJob:
        return EvalJob(c.body, self.task, self.size, self.protocol, self.params, self.seed, tag)

    def rung_job(self, c: Candidate, tag: str = "") -> EvalJob:
        """The rung evaluation of ``c``: ``ppo-short`` with the full parameters but ``total_timesteps = R``
        (so the cache keys it as what it is), on the run's seed."""
        assert self.rung is not None
        return EvalJob(c.body, self.task, self.size, RUNG_PROTOCOL, self.rung.params(self.params), self.seed, tag)


def rung_marked(result: EvalResult, rung: bool, rung_fitness: float | None = None) -> EvalResult:
    """``result`` with the screen's record fields in its details: ``rung`` (its fitness is a rung value),
    ``train_steps`` (env steps it was trained for) and, for a promoted body's full evaluation,
    ``rung_fitness`` (the rung value that promoted it; a resume ranks the generation by it)."""
    extra: dict[str, Any] = {"rung": rung, "train_steps": result.details.get("env_steps")}
    if not rung:
        extra["rung_fitness"] = rung_fitness
    return dataclasses.replace(result, details={**result.details, **extra})


MAX_FAILURE_SHARE = 0.5
"""A run stops ("stopped: ...", not "finished") once more than this share of its evaluations failed ..."""
MIN_EVALUATIONS_FOR_SHARE = 20
"""... among at least this many evaluations of the current session (so one bad body early cannot stop it)."""


def failure_stop_reason(failed: int, total: int, first_error: str | None,
                        max_share: float | None = MAX_FAILURE_SHARE,
                        min_evaluations: int = MIN_EVALUATIONS_FOR_SHARE) -> str | None:
    """The stop reason when ``failed`` of ``total`` evaluations passes the threshold, else None."""
    if max_share is None or total < max(1, min_evaluations) or failed <= max_share * total:
        return None
    why = f"; first error: {first_error[:300]}" if first_error else ""
    return (f"stopped: {failed} of the {total} evaluations of this session failed (over {100 * max_share:.0f}%{why}); "
            "the workers may be broken: check them (`autorobotist doctor`), then resume "
            "(`resume --retry-failed` re-evaluates the failures of the latest generation)")


class Observer:
    """Hooks called by :class:`SearchLoop`; override what you need."""

    before_commit = False
    """Called before the observers that commit (the run store's): for files that must exist once their
    evaluation is committed (a kept policy)."""

    def on_batch(self, generation: int, first_eval_index: int, candidates: list[Candidate],
                 searcher: Searcher) -> None: ...

    def on_result(self, generation: int, batch_pos: int, evaluated: Evaluated, result: EvalResult) -> None: ...

    def on_promoted(self, generation: int, batch_pos: int, evaluated: Evaluated, result: EvalResult) -> None:
        """A screened run's full evaluation of a body promoted past its rung (:meth:`on_result` had its rung
        result): the body's fitness is now ``evaluated.fitness``.  Default: :meth:`on_result` again."""
        self.on_result(generation, batch_pos, evaluated, result)

    def on_generation(self, generation: int, searcher: Searcher, evaluated: list[Evaluated]) -> None: ...

    def on_finish(self, searcher: Searcher, reason: str) -> None: ...


@dataclass
class PendingBatch:
    """A batch that was proposed (and perhaps partly evaluated) before the run stopped."""

    generation: int
    first_eval_index: int
    candidates: list[Candidate]
    done: dict[int, Evaluated] = field(default_factory=dict)
    """Batch position -> its recorded evaluation (a screened run: the rung's or, once promoted, the full one)."""
    rung_fitness: dict[int, float | None] = field(default_factory=dict)
    """A screened run: batch position -> the rung fitness of each position whose rung is done."""
    promoted: set[int] = field(default_factory=set)
    """A screened run: the positions whose full evaluation is recorded."""


class SearchLoop:
    """Drives a searcher until its budget is spent (or it cannot propose)."""

    def __init__(
        self,
        searcher: Searcher,
        settings: EvalSettings,
        executor: Executor,
        cache: EvalCache | None = None,
        observers: Sequence[Observer] = (),
        should_stop: Callable[[], bool] | None = None,
        max_failure_share: float | None = MAX_FAILURE_SHARE,
    ):
        self.searcher = searcher
        self.settings = settings
        self.executor = executor
        self.cache = cache
        self.observers = sorted(observers, key=lambda o: not getattr(o, "before_commit", False))
        """In the given order, those that write before the commit (:attr:`Observer.before_commit`) first."""
        self.should_stop = should_stop or (lambda: False)
        self.max_failure_share = max_failure_share
        """Stop once more than this share of this session's evaluations failed (None: never)."""
        self.failed = 0
        self.evaluated = 0
        self.first_error: str | None = None

    def _emit(self, hook: str, *args: Any) -> None:
        for obs in self.observers:
            if hook == "on_promoted" and not hasattr(obs, hook):  # an observer written without the screen
                obs.on_result(*args)
            else:
                getattr(obs, hook)(*args)

    def _evaluate(self, gen: int, eval_index: int, candidates: list[Candidate], positions: list[int],
                  done: dict[int, Evaluated], hook: str, make_job: Callable[[Candidate, str], EvalJob],
                  mark: Callable[[int, EvalResult], EvalResult] | None = None) -> None:
        """Evaluate ``candidates[p]`` for each ``p`` in ``positions`` not yet in ``done`` with ``make_job``;
        each result (after ``mark``) goes into ``done`` and to the observers' ``hook``."""
        todo = [i for i in positions if i not in done]
        jobs = [make_job(candidates[i], f"g{gen}p{i}") for i in todo]
        for k, result in evaluate_iter(jobs, self.executor, self.cache):
            pos = todo[k]
            if mark is not None:
                result = mark(pos, result)
            ev = Evaluated(candidates[pos], result.fitness, result.error, eval_index + pos)
            done[pos] = ev
            self.evaluated += 1
            if not result.ok:
                self.failed += 1
                self.first_error = self.first_error or result.error
            self._emit(hook, gen, pos, ev, result)

    def _screen(self, gen: int, eval_index: int, candidates: list[Candidate], done: dict[int, Evaluated],
                rung_fitness: dict[int, float | None], promoted: set[int]) -> None:
        """A screened generation: every candidate's rung, then the full protocol for the best ``keep`` of them.

        ``done`` ends with each pruned body's rung evaluation and each promoted body's full one;
        ``rung_fitness`` / ``promoted`` carry what a resumed generation had recorded."""
        rung = self.settings.rung
        assert rung is not None
        if len(candidates) <= rung.keep:  # every body is promoted: a rung would add its cost and change nothing
            full_done = {i: done[i] for i in promoted}

            def mark(pos: int, r: EvalResult) -> EvalResult:
                return rung_marked(r, rung=False, rung_fitness=rung_fitness.get(pos))

            # fresh bodies get the full protocol as their one evaluation; a recorded rung value is promoted
            self._evaluate(gen, eval_index, candidates, [i for i in range(len(candidates)) if i not in rung_fitness],
                           full_done, "on_result", self.settings.job, mark)
            self._evaluate(gen, eval_index, candidates, sorted(rung_fitness), full_done, "on_promoted",
                           self.settings.job, mark)
            done.update(full_done)
            promoted.update(full_done)
            return
        rung_done = {i: done[i] for i in rung_fitness}
        self._evaluate(gen, eval_index, candidates, list(range(len(candidates))), rung_done, "on_result",
                       self.settings.rung_job, lambda pos, r: rung_marked(r, rung=True))
        for pos, ev in rung_done.items():
            rung_fitness.setdefault(pos, ev.fitness)
            done.setdefault(pos, ev)
        best = rung.promote([rung_fitness[i] for i in range(len(candidates))])
        full_done = {i: done[i] for i in promoted}
        self._evaluate(gen, eval_index, candidates, best, full_done, "on_promoted", self.settings.job,
                       lambda pos, r: rung_marked(r, rung=False, rung_fitness=rung_fitness[pos]))
        for pos in best:
            done[pos] = full_done[pos]
            promoted.add(pos)

    def run(self, pending: PendingBatch | None = None) -> str:
        """Run to the end; returns the reason it stopped (``budget``, ``exhausted: ...``, ``stopped``,
        ``stopped: N of the last M evaluations failed ...`` past :data:`MAX_FAILURE_SHARE`)."""
        from autorobotist.search.base import SearchExhausted, SearchHalted

        s = self.searcher
        eval_index = pending.first_eval_index if pending else s.evaluations
        reason = "budget"
        while not s.done:
            if self.should_stop():
                reason = "stopped"
                break
            gen = s.generation
            if pending is not None and pending.generation == gen:
                candidates, done = pending.candidates, dict(pending.done)
                rung_fitness, promoted = dict(pending.rung_fitness), set(pending.promoted)
                eval_index = pending.first_eval_index
                pending = None
            else:
                try:
                    candidates = s.ask()
                except SearchExhausted as exc:
                    reason = f"exhausted: {exc}"
                    break
                except SearchHalted as exc:
                    reason = f"stopped: {exc}"
                    break
                done, rung_fitness, promoted = {}, {}, set()
                if not candidates:
                    reason = "exhausted: the searcher proposed nothing"
                    break
                self._emit("on_batch", gen, eval_index, candidates, s)
            if self.settings.rung is None:
                self._evaluate(gen, eval_index, candidates, list(range(len(candidates))), done, "on_result",
                               self.settings.job)
            else:
                self._screen(gen, eval_index, candidates, done, rung_fitness, promoted)
            evaluated = [done[i] for i in range(len(candidates))]
            s.tell(evaluated)
            self._emit("on_generation", gen, s, evaluated)
            eval_index += len(candidates)
            stop = failure_stop_reason(self.failed, self.evaluated, self.first_error, self.max_failure_share)
            if stop is not None:
                reason = stop
                break
        self._emit("on_finish", s, reason)
        return reason
