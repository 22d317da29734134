"""The benchmarks' one entry point: ``python bench/run.py NAME [ARGS...]``.

Every kept benchmark is a sub-command that runs its script with the rest of the command line
(``python bench/run.py NAME --help`` shows that script's own options); the measurements go to the data
rows under ``bench/data`` (one JSON line each) or, for the benchmarks without rows yet, to their section of
the page.  Two sub-commands read rows only:

- ``report``: write the benchmark page, ``bench/RESULTS.md``, from the rows (``bench/_pages.py``).
- ``calibrate``: compute the cost model's measured constants from the rows and write
  ``src/autorobotist/experiment/calibration.json`` (``bench/calibrate.py``).

``quick`` is what ``make bench`` runs: a few minutes on 2 cores, no network, no GPU, the page left alone.
The studies of what the fitness and the agent mean have an entry point of their own, ``studies/run.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _pages  # noqa: E402  (bench/_pages.py: the entry point and the page, shared with studies/run.py)

BENCHMARKS: dict[str, tuple[str, str]] = {
    "sim": ("bench_sim.py", "simulator speed, stock and patched builds side by side (and a ppo-short run)"),
    "sim-builds": ("bench_sim_builds.py", "env steps/s of stock, a reference patched wheel and the installed build"),
    "sim-floor": ("bench_sim_floor.py", "the patched substep against its arithmetic floor (profiling build)"),
    "ppo-speed": ("bench_ppo_speed.py", "the paper PPO evaluation's speed: reference loop, fast loop, C++ floor"),
    "protocols": ("bench_protocols.py", "the fitness protocols' timing and agreement on 5x5 Walker bodies"),
    "agent": ("bench_agent.py", "the agent's own overhead per generation (offline backend)"),
    "llm-concurrency": ("bench_llm_concurrency.py", "a generation's LLM phase, sequential against concurrent"),
    "llm-tokens": ("bench_llm_tokens.py", "tokens sent and received per operation and grid size"),
    "search": ("bench_search.py", "GA bookkeeping per generation and search runs"),
    "experiment": ("bench_experiment.py", "worker utilisation of an experiment and Ray's overhead"),
    "dispatch": ("bench_dispatch.py", "Ray dispatch cost per evaluation on one and two nodes"),
    "dryrun": ("bench_dryrun.py", "what the paper configs' --dry-run estimates"),
    "suite-stress": ("bench_suite_stress.py", "the test suite N times while every core is busy (make test-stress)"),
}
"""Sub-command name: (script in bench/, what it measures)."""

QUICK: list[tuple[str, list[str]]] = [
    ("sim", ["--steps", "100", "--bodies", "1", "--ppo-steps", "1024", "--no-write"]),
    ("protocols", ["timing", "--no-write", "--out", "{out}/protocols"]),
    ("calibrate", ["--check"]),
]
"""``quick``: the sub-commands and arguments ``make bench`` runs (``{out}``: its ``--out`` folder)."""


def calibrate(args: list[str]) -> int:
    import calibrate

    return calibrate.main(args)


def quick(args: list[str]) -> int:
    """The quick subset, one sub-command after the other in fresh processes; stops at the first failure."""
    import argparse
    import subprocess

    ap = argparse.ArgumentParser(prog="bench/run.py quick", description="the quick subset that make bench runs")
    ap.add_argument("--out", default="/tmp/autorobotist-bench", help="scratch folder for the runs' outputs")
    out = ap.parse_args(args).out
    for name, sub_args in QUICK:
        line = [sys.executable, str(Path(__file__)), name, *(a.format(out=out) for a in sub_args)]
        print(f"[bench quick] {' '.join(line[1:])}", flush=True)
        code = subprocess.call(line)
        if code:
            print(f"[bench quick] {name} failed (exit {code})", file=sys.stderr)
            return code
    return 0


ENTRY = _pages.Entry(page=_pages.BENCH, heading="benchmarks", doc=__doc__, scripts=BENCHMARKS, commands={
    "report": (_pages.BENCH.main, "write bench/RESULTS.md from bench/data (--check: only compare)"),
    "calibrate": (calibrate, "write the cost model's calibration.json from bench/data (--check: compare)"),
    "quick": (quick, "the quick subset make bench runs (--out DIR)"),
})
main = ENTRY.main


if __name__ == "__main__":
    sys.exit(main())
