"""The benchmarks' one entry point: ``python bench/run.py NAME [ARGS...]``.

Every kept benchmark is a sub-command that runs its script with the rest of the command line
(``python bench/run.py NAME --help`` shows that script's own options); the measurements go to the data
rows under ``bench/data`` (one JSON line each) or, for the benchmarks without rows yet, to their section of
the page.  Two sub-commands read rows only:

- ``report``: write the benchmark page, ``bench/RESULTS.md``, from the rows (``bench/report.py``).
- ``calibrate``: compute the cost model's measured constants from the rows and write
  ``src/autorobotist/experiment/calibration.json`` (``bench/calibrate.py``).

``quick`` is what ``make bench`` runs: a few minutes on 2 cores, no network, no GPU, the page left alone.
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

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
    "fidelity": ("bench_fidelity.py", "the fidelity panel: what cheaper protocols keep of the paper fitness"),
    "rung-screen": ("bench_rung_screen.py", "rung screening from the fidelity panel's curves (offline)"),
    "e1-ppo": ("bench_e1_ppo.py", "EvoGym 1.0's own PPO code beside the paper protocol"),
    "lr-schedule": ("bench_lr_schedule.py", "the paper and paper-decay learning-rate schedules side by side"),
    "rung-generation": ("bench_rung_generation.py", "one real generation under the rung screen and under paper"),
    "agent-fidelity": ("bench_agent_fidelity.py", "the parse corpus and Eq. 2 updates"),
    "evidence": ("bench_evidence.py", "the library's evidence under a scripted model on a loopback endpoint"),
    "ablations": ("bench_ablations.py", "the A1-A4 ablations of ablations-pusher at an affordable setting"),
}
"""Sub-command name: (script in bench/, what it measures)."""

QUICK: list[tuple[str, list[str]]] = [
    ("sim", ["--steps", "100", "--bodies", "1", "--ppo-steps", "1024", "--no-write"]),
    ("protocols", ["timing", "--no-write", "--out", "{out}/protocols"]),
    ("calibrate", ["--check"]),
]
"""``quick``: the sub-commands and arguments ``make bench`` runs (``{out}``: its ``--out`` folder)."""


def run_script(script: str, args: list[str]) -> int:
    """Run ``bench/SCRIPT`` as ``__main__`` with ``args`` as its command line; its exit status."""
    path = HERE / script
    saved = sys.argv[:]
    sys.argv = [str(path), *args]
    if str(HERE) not in sys.path:
        sys.path.insert(0, str(HERE))
    try:
        runpy.run_path(str(path), run_name="__main__")
    except SystemExit as stop:
        code = stop.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    finally:
        sys.argv = saved
    return 0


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


def usage() -> str:
    width = max(map(len, BENCHMARKS)) + 2
    lines = [__doc__.split("\n\n")[0], "", "usage: python bench/run.py NAME [ARGS...]", "", "benchmarks:"]
    lines += [f"  {name:<{width}}{what}" for name, (_, what) in BENCHMARKS.items()]
    lines += ["", "from the rows:",
              f"  {'report':<{width}}write bench/RESULTS.md from bench/data (--check: only compare)",
              f"  {'calibrate':<{width}}write the cost model's calibration.json from bench/data (--check: compare)",
              f"  {'quick':<{width}}the quick subset make bench runs (--out DIR)"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help", "help", "list"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if str(HERE) not in sys.path:
        sys.path.insert(0, str(HERE))
    if name == "report":
        import report

        return report.main(rest)
    if name == "calibrate":
        import calibrate

        return calibrate.main(rest)
    if name == "quick":
        return quick(rest)
    if name not in BENCHMARKS:
        print(f"unknown benchmark {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    return run_script(BENCHMARKS[name][0], rest)


if __name__ == "__main__":
    sys.exit(main())
