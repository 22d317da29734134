"""Simulator speed: environment steps per second with random actions, per task, at 5×5 and 10×10.

Usage::

    .venv/bin/python bench/bench_sim.py [--steps N] [--bodies K] [--seed S] [--tasks T ...]
                                        [--results bench/RESULTS.md]

For each size, ``K`` random feasible bodies are drawn with :func:`autorobotist.design.sample_body` (the
same bodies for every task).  Each body is stepped ``N`` times with uniform random actions in the action
space (the episode is reset, untimed, when it ends), on one pinned core.  The table gives the median
steps/s over the bodies and the min–max range.  ``--results`` writes the table, date and machine into
that file under ``## Simulator speed (bench/bench_sim.py)``, replacing only that section.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import platform
import statistics
import sys
import time
import warnings
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import gymnasium  # noqa: F401  (imported before our warning filter: it installs its own on import)
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _results import cpu_model, load_average

from autorobotist.design import Body, sample_body
from autorobotist.tasks import SIZES, TASKS, make_env

SECTION = "## Simulator speed (bench/bench_sim.py)"


@dataclass
class Row:
    """Steps/s of one task: ``rates[size]`` holds one rate per body."""

    task: str
    rates: dict[int, list[float]]
    unstable: int = 0


def pin_one_core() -> int:
    """Pin this process to one CPU and single-threaded BLAS; returns the CPUs available before."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    if not hasattr(os, "sched_setaffinity"):
        return os.cpu_count() or 1
    cpus = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpus[0]})
    return len(cpus)


def steps_per_second(task: str, size: int, body: Body, steps: int, seed: int) -> tuple[float, int]:
    """Time ``steps`` random-action steps of one body; returns (steps/s, unstable-simulation reports)."""
    env = make_env(task, size, body)
    rng = np.random.default_rng(seed)
    low, high, shape = env.action_space.low, env.action_space.high, env.action_space.shape
    log = io.StringIO()
    elapsed = 0.0
    done = 0
    with contextlib.redirect_stdout(log):  # upstream prints "SIMULATION UNSTABLE" on failures
        env.reset(seed=seed)
        while done < steps:
            action = rng.uniform(low, high, shape)
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(action)
            elapsed += time.perf_counter() - t0
            done += 1
            if terminated or truncated:
                env.reset()
    env.close()
    return steps / elapsed, log.getvalue().count("UNSTABLE")


def run(tasks: list[str], steps: int, n_bodies: int, seed: int) -> list[Row]:
    """Measure every task at every size; progress goes to stderr."""
    bodies = {
        size: [sample_body(size, np.random.default_rng([seed, size, k])) for k in range(n_bodies)]
        for size in SIZES
    }
    rows = []
    for task in tasks:
        row = Row(task, {size: [] for size in SIZES})
        for size in SIZES:
            for k, body in enumerate(bodies[size]):
                rate, unstable = steps_per_second(task, size, body, steps, seed + k)
                row.rates[size].append(rate)
                row.unstable += unstable
            print(f"{task} {size}x{size}: median {statistics.median(row.rates[size]):.0f} steps/s",
                  file=sys.stderr, flush=True)
        rows.append(row)
    return rows


def table(rows: list[Row]) -> str:
    """Markdown table: median steps/s (min–max) per size and the 10×10 / 5×5 ratio of medians."""
    head = ["task", *(f"{s}×{s} steps/s, median (min–max)" for s in SIZES), "10×10 / 5×5"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---", *["---:"] * (len(head) - 1)]) + "|"]
    for row in rows:
        cells = [row.task]
        for size in SIZES:
            r = row.rates[size]
            cells.append(f"{statistics.median(r):.0f} ({min(r):.0f}–{max(r):.0f})")
        ratio = statistics.median(row.rates[10]) / statistics.median(row.rates[5])
        cells.append(f"{ratio:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def section(
    rows: list[Row], steps: int, n_bodies: int, seed: int, n_cpus: int, load: tuple[float, float]
) -> str:
    """The RESULTS.md section: heading, run details, table; ``load`` is the load average at start, end."""
    date = datetime.now().astimezone().strftime("%a %b %d %H:%M:%S %Z %Y")
    unstable = sum(r.unstable for r in rows)
    command = f".venv/bin/python bench/bench_sim.py --steps {steps} --bodies {n_bodies} --seed {seed}"
    if [r.task for r in rows] != list(TASKS):
        command += " --tasks " + " ".join(r.task for r in rows)
    return "\n".join([
        SECTION,
        "",
        f"- Date: {date}",
        f"- Machine: {n_cpus} CPUs (`nproc`), {cpu_model()}; Python {platform.python_version()}; "
        f"one pinned core; 1-min load average {load[0]:.2f} at start, {load[1]:.2f} at end "
        "(above 1 means other processes competed for the cores)",
        f"- Command: `{command}`",
        f"- Per task and size: {n_bodies} random feasible bodies (`sample_body`, the same for every task), "
        f"{steps} timed steps each with uniform random actions; resets untimed; "
        f"{unstable} unstable-simulation reports.",
        "",
        table(rows),
        "",
    ])


def write_section(path: Path, text: str) -> None:
    """Put ``text`` into ``path`` in place of an existing :data:`SECTION` (up to the next ``## ``)."""
    if not path.exists():
        path.write_text("# Benchmark results\n\n" + text)
        return
    lines = path.read_text().splitlines(keepends=True)
    start = next((i for i, ln in enumerate(lines) if ln.strip() == SECTION), None)
    if start is None:
        body = "".join(lines).rstrip("\n")
        path.write_text(body + "\n\n" + text)
        return
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    tail = "".join(lines[end:])
    path.write_text("".join(lines[:start]) + text + ("\n" + tail if tail else ""))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=1000, help="timed steps per body (default 1000)")
    parser.add_argument("--bodies", type=int, default=5, help="random bodies per task and size (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="seed for bodies and actions (default 0)")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS), metavar="TASK")
    parser.add_argument("--results", type=Path, help="write the section into this Markdown file")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.bodies < 1:
        parser.error("--steps and --bodies must be at least 1")
    warnings.filterwarnings("ignore", message=".*is out of date", category=DeprecationWarning)
    n_cpus = pin_one_core()
    load_start = load_average()
    rows = run(args.tasks, args.steps, args.bodies, args.seed)
    text = section(rows, args.steps, args.bodies, args.seed, n_cpus, (load_start, load_average()))
    print(text)
    if args.results:
        write_section(args.results, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
