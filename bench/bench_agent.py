"""Agent overhead benchmark: per-generation cost of the Auto-Robotist agent itself.

Measures, with the offline backend and the instant ``debug`` protocol (so neither LLM latency nor
simulation is in the numbers):
- agent overhead per generation = wall time of ask + tell minus the time spent inside the backend;
- prompt sizes per operation (characters and estimated tokens = characters / 4) at 5×5 and 10×10;
- LLM calls per generation.

Usage: .venv/bin/python bench/bench_agent.py [--budget 250] [--results bench/RESULTS.md]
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
from _results import machine_line, write_section

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.llm import LLMBackend, make_backend
from autorobotist.run.loop import EvalSettings, Observer, SearchLoop
from autorobotist.search.auto import AgentConfig, AutoRobotist
from autorobotist.tasks import get_task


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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=int, default=250)
    ap.add_argument("--results", type=Path, default=None)
    args = ap.parse_args()
    rows = [bench(5, args.budget), bench(10, args.budget)]
    lines = ["| grid | generations | agent overhead / gen (median, max) | LLM calls / gen | backend time total |",
             "|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['size']}×{r['size']} | {r['generations']} | {r['overhead_median_s'] * 1000:.0f} ms, "
                     f"{r['overhead_max_s'] * 1000:.0f} ms | {r['calls_per_gen']:.1f} | {r['llm_s']:.2f} s |")
    ops = sorted({op for r in rows for op in r["prompt_chars"]})
    lines += ["", "Prompt size per operation (median characters; tokens ≈ characters / 4):", "",
              "| operation | 5×5 chars | 5×5 ≈tokens | 10×10 chars | 10×10 ≈tokens |", "|---|---:|---:|---:|---:|"]
    for op in ops:
        a, b = rows[0]["prompt_chars"].get(op, 0), rows[1]["prompt_chars"].get(op, 0)
        lines.append(f"| {op} | {a:.0f} | {a / 4:.0f} | {b:.0f} | {b / 4:.0f} |")
    table = "\n".join(lines)
    print(table)
    if args.results:
        write_section(args.results, "## Agent overhead (bench/bench_agent.py)",
                      f"{machine_line()}; offline backend, `debug` protocol, budget {args.budget}, Walker-v0.\n"
                      f"Overhead = wall time of ask + tell minus time inside the backend (goal < 1 s).\n\n{table}\n")

if __name__ == "__main__":
    main()
