"""Agent overhead benchmark: per-generation cost of the Auto-Robotist agent itself.

Measures, with the offline backend and the instant ``debug`` protocol (so neither LLM latency nor
simulation is in the numbers):
- agent overhead per generation = wall time of ask + tell minus the time spent inside the backend;
- prompt sizes per operation (characters and estimated tokens = characters / 4) at 5×5 and 10×10;
- LLM calls per generation.

One row per grid size (``bench/_results.make_row``) is appended to ``bench/data/agent-overhead.jsonl``
(``--no-write``: printed only); :func:`report` renders the section "Agent overhead" of bench/RESULTS.md
from the newest run's rows.

Usage: .venv/bin/python bench/bench_agent.py [--budget 250] [--no-write]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _results import append_rows, make_row, markdown_table, newest_run_of, rows_table, run_stamp

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.llm import LLMBackend, make_backend
from autorobotist.run.loop import EvalSettings, Observer, SearchLoop
from autorobotist.search.auto import AgentConfig, AutoRobotist
from autorobotist.tasks import get_task

DATA = Path(__file__).resolve().parent / "data" / "agent-overhead.jsonl"
SECTION = "## Agent overhead (bench/bench_agent.py)"


class Timed(LLMBackend):
    """Wraps a backend, timing each call and keeping prompt sizes per operation."""

    name = "timed"

    def __init__(self, inner: LLMBackend):
        super().__init__()
        self.inner = inner
        self.spent = 0.0
        self.prompts: dict[str, list[int]] = defaultdict(list)
        self.calls = 0

    @property
    def label(self) -> str:
        return self.inner.label

    def _complete(self, req):
        t = time.perf_counter()
        resp = self.inner.complete(req)
        self.spent += time.perf_counter() - t
        self.prompts[req.operation].append(len(req.prompt))
        self.calls += 1
        return resp


class GenTimer(Observer):
    def __init__(self, llm: Timed):
        self.llm = llm
        self.rows: list[tuple[float, float, int]] = []
        self._t = time.perf_counter()
        self._llm0 = 0.0
        self._calls0 = 0

    def on_generation(self, generation, searcher, evaluated):
        now = time.perf_counter()
        self.rows.append((now - self._t, self.llm.spent - self._llm0, self.llm.calls - self._calls0))
        self._t, self._llm0, self._calls0 = now, self.llm.spent, self.llm.calls


def bench(size: int, budget: int, task: str = "Walker-v0") -> dict:
    llm = Timed(make_backend("offline"))
    spec = get_task(task)
    agent = AutoRobotist(AgentConfig(size=size), budget, np.random.default_rng(0), llm, spec.name, spec.description)
    proto = make_protocol("debug")
    timer = GenTimer(llm)
    t0 = time.perf_counter()
    SearchLoop(agent, EvalSettings(spec.name, size, "debug", proto.params(), 0), InlineExecutor(), None,
               [timer]).run()
    wall = time.perf_counter() - t0
    overhead = [w - s for w, s, _ in timer.rows[1:]]  # generation 0 includes start-up
    return {
        "size": size, "generations": len(timer.rows), "wall_s": wall,
        "overhead_median_s": statistics.median(overhead), "overhead_max_s": max(overhead),
        "calls_per_gen": statistics.mean(c for _, _, c in timer.rows[1:]),
        "prompt_chars": {op: statistics.median(v) for op, v in sorted(llm.prompts.items())},
        "llm_s": llm.spent,
    }


def render(rows: list[dict]) -> str:
    """The section's text from agent-overhead rows (one per grid size)."""
    rows = sorted(rows, key=lambda r: r["params"]["size"])
    p = rows[0]["params"]
    grid = [f"{r['params']['size']}×{r['params']['size']}" for r in rows]
    ops = sorted({op for r in rows for op in r["figures"]["prompt_chars_median"]})
    chars = [[r["figures"]["prompt_chars_median"].get(op, 0) for r in rows] for op in ops]
    return "\n".join([
        f"Backend `{p['backend']}`, protocol `{p['protocol']}`, budget {p['budget']}, {p['task']}. Overhead = wall "
        "time of ask + tell minus time inside the backend (goal < 1 s), over the generations after the first.", "",
        rows_table(rows, [
            ("grid", lambda r: f"{r['params']['size']}×{r['params']['size']}"),
            ("generations", lambda r: str(r["figures"]["generations"])),
            ("agent overhead / gen (median, max)",
             lambda r: f"{r['figures']['overhead_median_ms']:.0f} ms, {r['figures']['overhead_max_ms']:.0f} ms"),
            ("LLM calls / gen", lambda r: f"{r['figures']['llm_calls_per_generation']:.1f}"),
            ("backend time total", lambda r: f"{r['figures']['backend_s']:.2f} s")]),
        "", "Prompt size per operation (median characters; tokens ≈ characters / 4):", "",
        markdown_table(["operation", *(f"{g} {unit}" for g in grid for unit in ("chars", "≈tokens"))],
                       [[op, *(f"{c:.0f}" if k % 2 == 0 else f"{c / 4:.0f}" for c in per for k in (0, 1))]
                        for op, per in zip(ops, chars, strict=True)])])


def report() -> str:
    """The body of the section "Agent overhead" of bench/RESULTS.md, from the newest run's rows."""
    rows, line = newest_run_of(DATA)
    return f"{line}\n\n{render(rows)}" if rows else line


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=int, default=250)
    ap.add_argument("--no-write", action="store_true", help=f"print the rows; append nothing to {DATA.name}")
    args = ap.parse_args()
    run = run_stamp()
    rows = []
    for size in (5, 10):
        r = bench(size, args.budget)
        rows.append(make_row("agent-overhead", {"size": size, "budget": args.budget, "task": "Walker-v0",
                                                "backend": "offline", "protocol": "debug"},
                             {"generations": r["generations"], "overhead_median_ms": r["overhead_median_s"] * 1e3,
                              "overhead_max_ms": r["overhead_max_s"] * 1e3,
                              "llm_calls_per_generation": r["calls_per_gen"], "backend_s": r["llm_s"],
                              "wall_s": r["wall_s"], "prompt_chars_median": r["prompt_chars"]}, run=run))
    print(render(rows))
    if not args.no_write:
        append_rows(DATA, rows)
        print(f"appended {len(rows)} rows to {DATA}; python bench/run.py report rewrites the page")


if __name__ == "__main__":
    main()
