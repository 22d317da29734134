"""LLM phase of one generation, one call after the other vs concurrent.

The agent (Walker-v0 5×5, the paper's defaults: 15 Path A slots over 5 elite parents) talks to a
loopback OpenAI-compatible fake (``bench/_fake_llm.py``) that sleeps ``--delay`` seconds (default 2)
per call, through the openai backend and the run's recording layer, as a run does.  Generation 0
(one ``propose_init`` call) is not timed; generation 1 is: its ``ask`` (the 5 Propose calls) and its
``tell`` (the library updates; with the fake's answers that is one ``add`` call, and no skill ever
forms, so no attribute / diagnose / merge).  Fitness is a made-up number per body: no simulation.

Each concurrency runs the same seed; the script checks that the generation's candidates and the
records' texts are identical across concurrencies ≥ 2 (1 is the interleaved order of earlier
versions, whose random draws may differ where a slot falls back to GA).

Usage: .venv/bin/python bench/bench_llm_concurrency.py [--delay 2] [--results bench/RESULTS.md]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _fake_llm import SlowDesigner
from _results import machine_line, write_section

from autorobotist.llm import OpenAIBackend, RecordingBackend
from autorobotist.search.auto import AgentConfig, AutoRobotist
from autorobotist.search.base import Evaluated

CONCURRENCIES = (1, 2, 4, 5, 8)


def _fitness(body_hash: str) -> float:
    return int(body_hash[:6], 16) / 0xFFFFFF


def one(base_url: str, concurrency: int) -> dict:
    records: list[dict] = []
    inner = OpenAIBackend("fake-model", base_url=base_url, max_retries=0)
    llm = RecordingBackend(inner, records.append, concurrency=concurrency)
    agent = AutoRobotist(AgentConfig(size=5), 75, np.random.default_rng(7), llm, "Walker-v0", warn=lambda m: None)
    cands = agent.ask()
    agent.tell([Evaluated(c, _fitness(c.body.hash), None, i) for i, c in enumerate(cands)])
    n0 = len(records)
    t0 = time.perf_counter()
    cands = agent.ask()
    t_ask = time.perf_counter() - t0
    agent.tell([Evaluated(c, _fitness(c.body.hash), None, 25 + i) for i, c in enumerate(cands)])
    t_gen = time.perf_counter() - t0
    ops = [r["operation"] for r in records[n0:]]
    return {"n": concurrency, "ask_s": t_ask, "gen_s": t_gen, "ops": ops,
            "bodies": [c.body.hash for c in cands], "texts": [r["text"] for r in records]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--delay", type=float, default=2.0, help="seconds the fake endpoint sleeps per call")
    ap.add_argument("--results", type=Path, default=None)
    args = ap.parse_args()
    os.environ["NO_PROXY"] = "127.0.0.1,localhost"
    rows = []
    with SlowDesigner(delay_s=args.delay) as fake:
        for n in CONCURRENCIES:
            rows.append(one(fake.base_url, n))
            print(f"concurrency {n}: ask {rows[-1]['ask_s']:.2f} s, generation {rows[-1]['gen_s']:.2f} s", flush=True)
    batched = [r for r in rows if r["n"] > 1]
    same = all(r["bodies"] == batched[0]["bodies"] and r["texts"] == batched[0]["texts"] for r in batched)
    seq = rows[0]
    ops = ", ".join(f"{seq['ops'].count(op)} {op}" for op in dict.fromkeys(seq["ops"]))
    lines = ["| llm_concurrency | Propose calls (ask) | ratio | whole generation (ask + tell) | ratio |",
             "|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['n']} | {r['ask_s']:.2f} s | {r['ask_s'] / seq['ask_s']:.2f}× | {r['gen_s']:.2f} s | "
                     f"{r['gen_s'] / seq['gen_s']:.2f}× |")
    table = "\n".join(lines)
    note = (f"Calls of generation 1: {ops}. Candidates and record texts identical across concurrency 2..8: "
            f"{'yes' if same else 'NO'}.\n\n"
            "The default (`llm_concurrency` unset, a language-model backend) is 5 = `elite_k`: all Propose calls "
            "of a generation at once. Only the Propose calls are concurrent; the library updates (attribute, "
            "add, diagnose, merge) stay one after the other. With the 9.3 calls per generation the offline "
            "heuristic makes at 5×5 (section \"Agent overhead\"), 5 of them Propose, a real model's generation "
            "would take (1 + 4.3) / 9.3 ≈ 0.57 of its sequential LLM time (arithmetic from those counts, not "
            "a measurement). Concurrency 1 keeps the interleaved order of earlier versions (each parent's "
            "skills drawn after the previous parent's answer was used), so its run may differ from the "
            "batched one where a Path A slot falls back to GA (docs/agent.md).")
    print(table)
    print(note)
    if args.results:
        write_section(args.results, "## LLM concurrency (bench/bench_llm_concurrency.py)",
                      f"{machine_line()}; the agent (Walker-v0 5×5, paper defaults: 15 Path A slots over 5 elite "
                      f"parents) through the openai backend and the recording layer, against a loopback fake "
                      f"OpenAI-compatible endpoint sleeping {args.delay:g} s per call; generation 1 timed, "
                      f"no simulation.\n\n{table}\n\n{note}\n")
    if not same:
        sys.exit(1)


if __name__ == "__main__":
    main()
