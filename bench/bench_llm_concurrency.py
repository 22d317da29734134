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

One row per concurrency (``bench/_results.make_row``) is appended to ``bench/data/llm-concurrency.jsonl``
(``--no-write``: printed only); :func:`report` renders the section "LLM concurrency" of bench/RESULTS.md
from the newest run's rows.

Usage: .venv/bin/python bench/bench_llm_concurrency.py [--delay 2] [--no-write]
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
from _results import append_rows, make_row, newest_run_of, rows_table, run_stamp

from autorobotist.llm import OpenAIBackend, RecordingBackend
from autorobotist.search.auto import AgentConfig, AutoRobotist
from autorobotist.search.base import Evaluated

CONCURRENCIES = (1, 2, 4, 5, 8)
DATA = Path(__file__).resolve().parent / "data" / "llm-concurrency.jsonl"
SECTION = "## LLM concurrency (bench/bench_llm_concurrency.py)"
NOTE = ("The default (`llm_concurrency` unset, a language-model backend) is 5 = `elite_k`: all Propose calls of a "
        "generation at once. Only the Propose calls are concurrent; the library updates (attribute, add, diagnose, "
        "merge) stay one after the other. Concurrency 1 is the interleaved order (each parent's skills drawn after "
        "the previous parent's answer was used), so its run may differ from the batched one where a Path A slot "
        "falls back to GA (docs/agent.md).")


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


def render(rows: list[dict]) -> str:
    """The section's text from llm-concurrency rows (one per concurrency)."""
    rows = sorted(rows, key=lambda r: r["params"]["concurrency"])
    seq = rows[0]["figures"]
    p = rows[0]["params"]
    calls = ", ".join(f"{n} {op}" for op, n in seq["calls"].items())
    same = all(r["figures"]["identical_across_batched"] for r in rows)
    return "\n".join([
        f"The agent ({p['task']} {p['size']}×{p['size']}, paper defaults: 15 Path A slots over 5 elite parents) "
        "through the openai backend and the recording layer, against a loopback fake OpenAI-compatible endpoint "
        f"sleeping {p['delay_s']:g} s per call; generation 1 timed, no simulation.", "",
        rows_table(rows, [
            ("llm_concurrency", lambda r: str(r["params"]["concurrency"])),
            ("Propose calls (ask)", lambda r: f"{r['figures']['ask_s']:.2f} s"),
            ("ratio", lambda r: f"{r['figures']['ask_s'] / seq['ask_s']:.2f}×"),
            ("whole generation (ask + tell)", lambda r: f"{r['figures']['generation_s']:.2f} s"),
            ("ratio", lambda r: f"{r['figures']['generation_s'] / seq['generation_s']:.2f}×")]),
        "", f"Calls of generation 1: {calls}. Candidates and record texts identical across the concurrencies "
            f"above 1: {'yes' if same else 'NO'}.", "", NOTE])


def report() -> str:
    """The body of the section "LLM concurrency" of bench/RESULTS.md, from the newest run's rows."""
    rows, line = newest_run_of(DATA)
    return f"{line}\n\n{render(rows)}" if rows else line


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--delay", type=float, default=2.0, help="seconds the fake endpoint sleeps per call")
    ap.add_argument("--no-write", action="store_true", help=f"print the rows; append nothing to {DATA.name}")
    args = ap.parse_args()
    os.environ["NO_PROXY"] = "127.0.0.1,localhost"
    got = []
    with SlowDesigner(delay_s=args.delay) as fake:
        for n in CONCURRENCIES:
            got.append(one(fake.base_url, n))
            print(f"concurrency {n}: ask {got[-1]['ask_s']:.2f} s, generation {got[-1]['gen_s']:.2f} s", flush=True)
    batched = [r for r in got if r["n"] > 1]
    same = all(r["bodies"] == batched[0]["bodies"] and r["texts"] == batched[0]["texts"] for r in batched)
    run = run_stamp()
    rows = [make_row("llm-concurrency", {"concurrency": r["n"], "delay_s": args.delay, "task": "Walker-v0", "size": 5},
                     {"ask_s": r["ask_s"], "generation_s": r["gen_s"],
                      "calls": {op: r["ops"].count(op) for op in dict.fromkeys(r["ops"])},
                      "identical_across_batched": same}, run=run) for r in got]
    print(render(rows))
    if not args.no_write:
        append_rows(DATA, rows)
        print(f"appended {len(rows)} rows to {DATA}; python bench/run.py report rewrites the page")
    if not same:
        sys.exit(1)


if __name__ == "__main__":
    main()
