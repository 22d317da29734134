"""Env steps per second of three simulator builds side by side: stock, a reference patched wheel
("before") and the installed patched build ("after"), every task at both sizes.

Usage::

    .venv/bin/python bench/bench_sim_builds.py --before WHEEL [--steps N] [--bodies K] [--seed S]
                                               [--tasks T ...] [--sizes 5 10] [--report-only]

One worker process per build, all pinned to the same core and driven in turn by this process, 50
steps at a time (the order of the builds rotates every turn), so that the three see the same machine
load.  ``before`` is a patched evogym wheel (e.g. one cached by scripts/setup.sh under
``.cache/wheels/<patch id>/``), unpacked once under ``.cache/sim-builds/`` and put first on that
worker's ``PYTHONPATH``; ``after`` is the installed evogym, ``stock`` its ``AUTOROBOTIST_SIMULATOR=stock``
extension.  Bodies: ``K`` random feasible ones per size (:func:`autorobotist.design.sample_body`, the
bench_sim seeds), ``N`` steps each of seeded uniform random actions (resets untimed); rates are env
steps per second of process CPU time.

One row per (task, size, body) goes to ``bench/data/sim-builds.jsonl`` in the shared row format
(``_results.make_row``: params the body, steps and the builds' ids, figures the three rates); a
(task, size, body) already there for the same three builds, CPU and step count is not measured
again.  Every run (and ``--report-only``) rewrites the section "Simulator builds side by side" of
``bench/RESULTS.md`` from the rows: for each (before, after) pair of builds, newest first, per
(task, size) the median rates and the medians of the per-body ratios.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from _results import JsonWorker

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DATA = HERE / "data" / "sim-builds.jsonl"
RESULTS = HERE / "RESULTS.md"
SECTION = "## Simulator builds side by side (bench/bench_sim_builds.py)"
CACHE = ROOT / ".cache" / "sim-builds"
BUILDS = ("stock", "before", "after")
CHUNK = 50


def _commit() -> str:
    from _results import git_commit

    return git_commit(ROOT)


def unpack(wheel: Path) -> Path:
    """The directory holding ``wheel``'s ``evogym`` package (unpacked once)."""
    out = CACHE / (wheel.parent.name + "-" + wheel.stem)
    if not (out / "evogym").is_dir():
        tmp = out.with_suffix(".tmp")
        with zipfile.ZipFile(wheel) as z:
            z.extractall(tmp)
        tmp.rename(out)
    return out


def _worker() -> None:
    """Serve requests (JSON lines on stdin) in this process's build (``_results.serve_sim_requests``)."""
    sys.path.insert(0, str(HERE))
    from _results import serve_sim_requests

    serve_sim_requests()


def _start_worker(build: str, before: Path | None) -> JsonWorker:
    """One worker process per build (``before``: the reference wheel's folder first on ``PYTHONPATH``); its
    greeting names the build ids it loaded."""
    env = dict(os.environ, AUTOROBOTIST_SIMULATOR="stock" if build == "stock" else "patched",
               OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    path = [str(ROOT / "src"), env.get("PYTHONPATH", "")]
    if build == "before":
        path.insert(0, str(before))
    env["PYTHONPATH"] = os.pathsep.join(p for p in path if p)
    sys.path.insert(0, str(HERE))
    from _results import JsonWorker

    return JsonWorker(__file__, env)


def report() -> str:
    """This benchmark's section body from the rows: one table per (before, after) pair of builds, newest first."""
    sys.path.insert(0, str(HERE))
    from _results import flat_row, read_jsonl

    rows = [flat_row(r) for r in read_jsonl(DATA)]
    if not rows:
        return "No rows yet."
    pairs = list(dict.fromkeys((r["patch_before"], r["patch_after"]) for r in reversed(rows)))
    lines = [f"Env steps per second of process CPU time, three workers pinned to one core taking turns every "
             f"{CHUNK} steps (`bench/bench_sim_builds.py`; rows in `bench/data/sim-builds.jsonl`): `stock`, a "
             "reference patched build (`before`) and another (`after`). Median over the bodies; ratios are "
             "medians of the per-body ratios (min–max). The machine is shared: compare within a table.", ""]
    for pair in pairs:
        cells: dict[tuple[str, int], list[dict]] = {}
        for r in rows:
            if (r["patch_before"], r["patch_after"]) == pair:
                cells.setdefault((r["task"], int(r["size"])), []).append(r)
        some = [r for rs in cells.values() for r in rs]
        loads = [r["load"] for r in some]
        lines += [f"### `{pair[1]}` against `{pair[0]}`", "",
                  f"Commit {some[-1]['commit']}, CPU {some[0]['cpu']}, 1-min load {min(loads):.1f}–{max(loads):.1f} "
                  "while measuring.", "",
                  "| task | grid | bodies × steps | stock | before | after | after / before | after / stock |",
                  "|---|---|---|---:|---:|---:|---:|---:|"]
        ratios10 = []
        for (task, size), rs in sorted(cells.items(), key=lambda c: (c[0][1], c[0][0])):
            med = {b: statistics.median(r[f"sps_{b}"] for r in rs) for b in BUILDS}
            ab = [r["sps_after"] / r["sps_before"] for r in rs]
            ast = [r["sps_after"] / r["sps_stock"] for r in rs]
            if size == 10:
                ratios10.append(statistics.median(ab))
            lines.append(f"| {task} | {size}×{size} | {len(rs)} × {rs[0]['steps']} | {med['stock']:.0f} | "
                         f"{med['before']:.0f} | {med['after']:.0f} | **{statistics.median(ab):.2f}×** "
                         f"({min(ab):.2f}–{max(ab):.2f}) | {statistics.median(ast):.2f}× "
                         f"({min(ast):.2f}–{max(ast):.2f}) |")
        if ratios10:
            lines += ["", f"Median over the 10×10 tasks of after / before: **{statistics.median(ratios10):.2f}×**."]
        lines.append("")
    return "\n".join(lines)



def write_report() -> None:
    """Rewrite this benchmark's section of the page (``python bench/run.py report`` rewrites the whole page)."""
    sys.path.insert(0, str(HERE))
    from _results import write_section

    write_section(RESULTS, SECTION, report())


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv == ["--worker"]:
        _worker()
        return 0
    from autorobotist.tasks import SIZES, TASKS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", type=Path, help="the reference patched wheel (.whl)")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--bodies", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS), metavar="TASK")
    ap.add_argument("--sizes", nargs="+", type=int, default=list(SIZES), choices=list(SIZES))
    ap.add_argument("--report-only", action="store_true", help="rewrite the RESULTS.md section from the data only")
    args = ap.parse_args(argv)
    if args.report_only:
        write_report()
        return 0
    if args.before is None or not args.before.is_file():
        ap.error("--before WHEEL is required (a patched evogym wheel)")
    sys.path.insert(0, str(HERE))
    from _results import append_row, cpu_model, flat_row, load_average, make_row, read_jsonl

    before = unpack(args.before)
    workers = {b: _start_worker(b, before) for b in BUILDS}
    ids = {b: w.greeting for b, w in workers.items()}
    if ids["stock"]["build"] != "stock" or "stock" in (ids["before"]["build"], ids["after"]["build"]):
        ap.error(f"need the stock build and two patched ones; got {ids}")
    cpu = cpu_model()
    done = {(r["task"], int(r["size"]), int(r["body"])) for r in map(flat_row, read_jsonl(DATA))
            if (r["patch_before"], r["patch_after"], r["cpu"], r["steps"]) ==
            (ids["before"]["patch"], ids["after"]["patch"], cpu, args.steps)}
    turn = 0
    try:
        for size in args.sizes:
            for task in args.tasks:
                for k in range(args.bodies):
                    if (task, size, k) in done:
                        continue
                    load = load_average()
                    for b in BUILDS:
                        workers[b].ask({"kind": "open", "task": task, "size": size, "body": k, "seed": args.seed})
                    cpu_s = dict.fromkeys(BUILDS, 0.0)
                    left = args.steps
                    while left > 0:
                        n = min(CHUNK, left)
                        order = BUILDS[turn % 3:] + BUILDS[:turn % 3]
                        turn += 1
                        for b in order:
                            cpu_s[b] += workers[b].ask({"kind": "run", "steps": n})["cpu"]
                        left -= n
                    for b in BUILDS:
                        workers[b].ask({"kind": "close"})
                    figures = {f"sps_{b}": args.steps / cpu_s[b] for b in BUILDS}
                    append_row(DATA, make_row(
                        "sim-builds", {"task": task, "size": size, "body": k, "steps": args.steps, "seed": args.seed,
                                       "patch_before": ids["before"]["patch"], "patch_after": ids["after"]["patch"]},
                        figures, commit=_commit(), cpu=cpu, load=round(load, 2)))
                    print(f"{task} {size}x{size} body {k}: stock {figures['sps_stock']:.0f}, before "
                          f"{figures['sps_before']:.0f}, after {figures['sps_after']:.0f} steps/s, load {load:.1f}",
                          file=sys.stderr, flush=True)
    finally:
        for w in workers.values():
            w.close()
    write_report()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
