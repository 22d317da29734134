"""Observers of the search loop: the run store writer, the live progress display, the kept PPO
controllers and the agent's skill-library snapshots."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

from autorobotist.evaluation.types import EvalResult
from autorobotist.run.loop import EvalSettings, Observer
from autorobotist.sanitize import scrub_text
from autorobotist.search.base import Candidate, Evaluated, Searcher
from autorobotist.skills.library import SkillLibrary, json_text
from autorobotist.store.run import EvalRecord, RunStore


def generation_stats(evaluated: list[Evaluated]) -> dict[str, Any]:
    ok = [e.fitness for e in evaluated if e.ok]
    stats: dict[str, Any] = {"n": len(evaluated), "failed": len(evaluated) - len(ok)}
    if ok:
        ok_sorted = sorted(ok)
        stats.update(max=ok_sorted[-1], min=ok_sorted[0], mean=math.fsum(ok) / len(ok),
                     median=ok_sorted[len(ok) // 2])
    origins: dict[str, int] = {}
    for e in evaluated:
        origins[e.candidate.origin] = origins.get(e.candidate.origin, 0) + 1
    stats["origins"] = origins
    return stats


class StoreObserver(Observer):
    """Writes batches, evaluations and generation snapshots to the run store, each atomically."""

    def __init__(self, store: RunStore, settings: EvalSettings):
        self.store = store
        self.settings = settings

    def on_batch(self, generation: int, first_eval_index: int, candidates: list[Candidate],
                 searcher: Searcher) -> None:
        self.store.write_batch(generation, first_eval_index, [c.to_dict() for c in candidates],
                               searcher.state_dict())

    def on_result(self, generation: int, batch_pos: int, evaluated: Evaluated, result: EvalResult) -> None:
        c = evaluated.candidate
        protocol, params = self.settings.protocol, self.settings.params
        if result.details.get("rung"):  # a screened run's rung evaluation: recorded as the job it was
            protocol, params = result.job.protocol, result.job.protocol_params
        self.store.write_evaluation(
            EvalRecord(
                evaluated.eval_index, generation, batch_pos, c.body.to_list(), c.body.hash, c.parent,
                c.origin, c.meta, result.fitness, result.error, protocol,
                params, self.settings.seed, result.wall_s, result.cached, result.details,
            )
        )

    def on_generation(self, generation: int, searcher: Searcher, evaluated: list[Evaluated]) -> None:
        # every evaluation of this generation is already recorded: the best so far is their maximum
        self.store.write_generation(generation, searcher.population(), searcher.state_dict(),
                                    self.store.best_fitness(), generation_stats(evaluated))

    def on_finish(self, searcher: Searcher, reason: str) -> None:
        status = "finished" if reason == "budget" else ("stopped" if reason.startswith("stopped") else "exhausted")
        self.store.set_meta("status", status)
        self.store.set_meta("stop_reason", reason)
        self.store.set_meta("finished", str(time.time()))


def _is_terminal(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):  # no isatty, or a closed stream
        return False


class ProgressObserver(Observer):
    """Progress on stderr: on a terminal a live bar (evaluations done/budget, generation, best fitness,
    ETA); in a log (stderr is a file or a pipe) one line per generation instead of the bar's
    carriage-return frames: the generation, the best so far, evaluations done/budget, failures, elapsed."""

    def __init__(self, budget: int, done: int = 0, best: float | None = None, label: str = "",
                 enabled: bool = True, stream: Any = None):
        from tqdm import tqdm

        self.best = best
        self.failed = 0
        self.done = done
        self.budget = budget
        self.label = label or "search"
        self.stream = stream if stream is not None else sys.stderr
        self.lines = enabled and not _is_terminal(self.stream)
        """One line per generation (a log) instead of the bar (a terminal)."""
        self.t0 = time.perf_counter()
        self.bar = tqdm(total=budget, initial=done, desc=self.label, unit="eval",
                        disable=not enabled or self.lines, file=self.stream, dynamic_ncols=True, mininterval=0.5,
                        bar_format="{desc}: {n_fmt}/{total_fmt} evals |{bar}| {postfix} "
                                   "[{elapsed}<{remaining}]")
        self._postfix(0)

    def _best_text(self) -> str:
        return "-" if self.best is None or math.isinf(self.best) else f"{self.best:.3f}"

    def _postfix(self, gen: int) -> None:
        extra = f" failed={self.failed}" if self.failed else ""
        self.bar.set_postfix_str(f"gen={gen} best={self._best_text()}{extra}")

    def on_result(self, generation: int, batch_pos: int, evaluated: Evaluated, result: EvalResult) -> None:
        if evaluated.ok:
            self.best = evaluated.fitness if self.best is None else max(self.best, evaluated.fitness)
        else:
            self.failed += 1
        self.done += 1
        self.bar.update(1)
        self._postfix(generation)

    def on_promoted(self, generation: int, batch_pos: int, evaluated: Evaluated, result: EvalResult) -> None:
        """A promoted body's full evaluation: the same body again, so the best may change but not the count."""
        if evaluated.ok:
            self.best = evaluated.fitness if self.best is None else max(self.best, evaluated.fitness)
        else:
            self.failed += 1
        self._postfix(generation)

    def on_generation(self, generation: int, searcher: Searcher, evaluated: list[Evaluated]) -> None:
        if not self.lines:
            return
        from tqdm import tqdm

        failed = f", {self.failed} failed" if self.failed else ""
        elapsed = tqdm.format_interval(time.perf_counter() - self.t0)
        print(f"{self.label}: generation {generation}: best {self._best_text()}, {self.done}/{self.budget} "
              f"evaluations{failed}, {elapsed} elapsed", file=self.stream, flush=True)

    def on_finish(self, searcher: Searcher, reason: str) -> None:
        self.bar.close()


def parse_keep_policies(spec: Any, what: str = "--keep-policies") -> int | None:
    """``"none"`` → 0, ``"all"`` → None (no limit), ``"top-K"`` → K (K >= 1); otherwise a ValueError
    naming ``what`` (the flag or config key the value came from)."""
    text = spec.strip().lower() if isinstance(spec, str) else spec
    if text == "none":
        return 0
    if text == "all":
        return None
    if isinstance(text, str) and text.startswith("top-") and text[4:].isdigit() and int(text[4:]) >= 1:
        return int(text[4:])
    raise ValueError(f"{what} must be 'none', 'all' or 'top-K' with K >= 1 (e.g. top-5), got {text!r}")


def normalise_keep_policies(spec: Any, what: str = "--keep-policies") -> str:
    """The canonical spelling of a valid value (``Top-3`` → ``top-3``); errors as :func:`parse_keep_policies`."""
    parse_keep_policies(spec, what)
    return spec.strip().lower()


class PolicyObserver(Observer):
    """Keeps the trained controllers (artifact ``"policy"``) of a run's best bodies in ``<run>/policies/``.

    One file per body, ``policies/<body_hash>.npz`` (written atomically), so ``rollout`` shows a body
    moving under the controller that earned its fitness.  With a limit K only the K best bodies'
    files stay (ranked as ``show`` ranks them); a resumed run continues from the files present.

    Its :meth:`on_result` runs before the store's (:attr:`before_commit`): a policy is on disk before its
    evaluation is committed, so a write that fails (a full disk) leaves that evaluation uncommitted, and
    ``resume`` evaluates it again and writes its policy.  A failed write removes its partial file, and a
    start or resume removes the ``policies/*.tmp`` that a killed run left.
    """

    before_commit = True

    def __init__(self, store: RunStore, spec: str):
        self.store = store
        self.limit = parse_keep_policies(spec)
        self.folder = store.path / "policies"
        for stale in sorted(self.folder.glob("*.tmp")) if self.folder.is_dir() else []:
            stale.unlink(missing_ok=True)

    def on_result(self, generation: int, batch_pos: int, evaluated: Evaluated, result: EvalResult) -> None:
        from autorobotist.store.run import ranked_records

        data = result.artifacts.get("policy")
        if self.limit == 0 or data is None or not result.ok:
            return
        keep: set[str] | None = None
        if self.limit is not None:  # the committed evaluations and this one, which is not committed yet
            this = EvalRecord(evaluated.eval_index, generation, batch_pos, [], evaluated.candidate.body.hash, None,
                              "", {}, result.fitness, None, "", {}, 0, 0.0, False, {})
            records = [r for r in self.store.evaluations() if r.eval_index != this.eval_index] + [this]
            keep = {r.body_hash for r in ranked_records(records)[: self.limit]}
            if evaluated.candidate.body.hash not in keep:
                return
        self.folder.mkdir(exist_ok=True)
        target = self.folder / f"{evaluated.candidate.body.hash}.npz"
        tmp = target.with_suffix(".tmp")
        try:
            tmp.write_bytes(data)
            tmp.replace(target)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        if keep is not None:
            for f in self.folder.glob("*.npz"):
                if f.stem not in keep:
                    f.unlink(missing_ok=True)


class LibraryObserver(Observer):
    """Writes the library after every generation: ``library.json`` and ``library/gen_NNNN.json``."""

    def __init__(self, run_dir: Path):
        self.dir = Path(run_dir)

    def on_generation(self, generation: int, searcher: Searcher, evaluated: list[Evaluated]) -> None:
        self.write(generation, searcher.library)  # type: ignore[attr-defined]

    def write(self, generation: int, lib: SkillLibrary) -> None:
        snap = self.dir / "library"
        snap.mkdir(parents=True, exist_ok=True)
        text = scrub_text(json_text(lib.to_dict()))
        for path in (snap / f"gen_{generation:04d}.json", self.dir / "library.json"):
            tmp = path.with_suffix(".json.tmp")
            tmp.write_text(text + "\n")
            tmp.replace(path)


def committed_library(store: RunStore) -> tuple[int, SkillLibrary] | None:
    """(generation, library) of the run's last committed generation, or None (no generation yet).

    The library is part of each generation's commit (inside the searcher state), so this is right
    even when a crash came between the commit and the ``library.json`` write.
    """
    last = store.last_generation()
    state = (last or {}).get("searcher_state", {}).get("library")
    if last is None or state is None:
        return None
    lib = SkillLibrary()
    lib.load_state_dict(state)
    return int(last["generation"]), lib
