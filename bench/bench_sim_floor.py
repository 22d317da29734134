"""How far the patched simulator's physics substep is from the arithmetic it has to do: work counts,
a per-phase native profile and the "floor", per task and size.

Usage::

    .venv/bin/python bench/bench_sim_floor.py [--tasks T ...] [--sizes 5 10] [--steps N] [--bodies K]
                                              [--seed S] [--report-only]

Builds (once, cached under ``.cache/sim-floor/``) a *profiling build* of the patched extension: the
same sources (``scripts/evogym_patch``) compiled with ``-DFS_PROFILE``, which adds to
``FastStatic.cpp``

- CPU-time timers (this thread's) around each phase of a substep (``refit``: the moving objects' bounding-box
  trees and the static objects' change check; ``collide``: the tree walk, point-in-voxel tests,
  contact forces and the self-collision counts; ``actuators``; ``rk4``: the four force evaluations
  and the RK4 combination; ``constraints``: the edge constraints; ``true_vel``; ``self_check``: the
  end-of-substep self-collision answer);
- counts of the work: points, compact points, springs, node pairs the walk visits, leaf pairs,
  voxel pairs tested, point-in-voxel tests, contacts, ground-contact evaluations, refitted nodes;
- the *floor*: every 16th substep logs its work (the node pairs visited, the point-in-voxel tests,
  the contacts and their candidate edges, the refitted nodes) and replays that arithmetic, in the
  same order, on flat arrays (no recursion, no per-object containers, no bookkeeping), timing each
  part; those substeps are not in the phase timers.

Each (task, size) runs ``K`` random feasible bodies (:func:`autorobotist.design.sample_body`, the
bench_sim seeds) for ``N`` steps of seeded uniform random actions in a worker process whose
``evogym.simulator_cpp`` is the profiling build (a copy of the installed evogym package with that
extension, first on ``PYTHONPATH``).  Rows go to ``bench/data/sim-floor.jsonl``, one per (task,
size, phase): ``kind`` ``count`` (mean per substep), ``phase`` (µs per substep) or ``floor`` (µs per
substep); a (task, size) whose rows for this commit's physics id and this CPU are present is not
measured again.  The rows are in the shared format (``bench/_results.make_row``): ``what`` is the kind,
``params`` the settings of :data:`PARAMS` (the phase among them), ``figures`` the measured numbers; ``load``
is the 1-minute load average before the (task, size) ran.  Every run (and ``--report-only``) rewrites the
section "Simulator floor" of ``bench/RESULTS.md`` from the rows: the newest per (task, size, kind, phase).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import io
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DATA = HERE / "data" / "sim-floor.jsonl"
RESULTS = HERE / "RESULTS.md"
SECTION = "## Simulator floor (bench/bench_sim_floor.py)"
CACHE = ROOT / ".cache" / "sim-floor"
PATCH = ROOT / "scripts" / "evogym_patch"
STOCK_SRC = ROOT / ".cache" / "build" / "evogym-2.0.0"  # the sdist with setup.sh's build fixes

PARAMS = ("task", "size", "bodies", "steps", "seed", "build", "phase")
"""The fields of a row's ``params``: what identifies the measurement (the rest are its ``figures``)."""

# the FS_PROFILE block of FastStatic.cpp: timer and counter slots, in order
TIMERS = ("refit", "collide", "actuators", "rk4", "constraints", "true_vel", "self_check",
          "floor_springs", "floor_broad", "floor_narrow", "floor_contacts", "floor_refit")
COUNTS = ("substeps", "timed", "points", "compact_points", "points_m_f", "points_m", "springs_12",
          "springs_34", "node_pairs", "leaf_pairs", "voxel_pair_tests", "point_tests", "point_hits",
          "contacts", "contact_candidates", "ground_evals", "refit_nodes", "edges", "floor_runs")
PHASES = TIMERS[:7]
FLOORS = TIMERS[7:]
DEFAULT_CELLS = (("Walker-v0", 10), ("Carrier-v0", 10), ("BridgeWalker-v0", 10), ("Climber-v0", 10),
                 ("BridgeWalker-v0", 5))


def _commit() -> str:
    from _results import git_commit

    return git_commit(ROOT)


def _apply_module() -> Any:
    import importlib.util

    spec = importlib.util.spec_from_file_location("evogym_patch_apply", PATCH / "apply.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _sync(new: Path, old: Path) -> None:
    """Make ``old`` a copy of ``new``, touching only the files whose content differs (so that an
    incremental build recompiles only what changed)."""
    import filecmp

    for f in new.rglob("*"):
        if f.is_file() and not f.is_symlink():
            g = old / f.relative_to(new)
            if not g.exists() or not filecmp.cmp(f, g, shallow=False):
                g.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(f, g)


def build_profiling(python: str = sys.executable) -> Path:
    """The profiling build's evogym package directory, rebuilt (incrementally) when the patch changed."""
    apply = _apply_module()
    stamp = apply.patch_id() + "+FS_PROFILE"
    out = CACHE / "profile"
    overlay, src, build, lib = out / "site", out / "src", out / "build", out / "lib"
    if (out / "stamp").is_file() and (out / "stamp").read_text() == stamp and (overlay / "evogym").is_dir():
        return overlay
    if not (STOCK_SRC / "evogym" / "simulator").is_dir():
        raise SystemExit(f"{STOCK_SRC} is missing: run scripts/setup.sh (it prepares the sdist there)")
    fresh = out / "src.new"
    shutil.rmtree(fresh, ignore_errors=True)
    shutil.copytree(STOCK_SRC, fresh, ignore=shutil.ignore_patterns("build"), symlinks=True)
    subprocess.run([python, str(PATCH / "apply.py"), str(fresh)], check=True, stdout=subprocess.DEVNULL)
    _sync(fresh, src)
    shutil.rmtree(fresh)
    import pybind11

    if not (build / "Makefile").is_file():
        env = dict(os.environ, CXXFLAGS='-DVERSION_INFO=\\"2.0.0\\" -DFS_PROFILE')
        build.mkdir(parents=True, exist_ok=True)
        subprocess.run(["cmake", str(src / "evogym" / "simulator"), f"-DCMAKE_LIBRARY_OUTPUT_DIRECTORY={lib}",
                        f"-DPYTHON_EXECUTABLE={python}", "-DCMAKE_BUILD_TYPE=Release",
                        f"-Dpybind11_DIR={pybind11.get_cmake_dir()}"], cwd=build, env=env, check=True,
                       stdout=subprocess.DEVNULL)
    subprocess.run(["nice", "cmake", "--build", ".", "--", f"-j{os.cpu_count() or 2}"], cwd=build, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    so = sorted(lib.glob("simulator_cpp*.so"))
    if len(so) != 1:
        raise SystemExit(f"profiling build: expected one simulator_cpp*.so in {lib}, found {so}")
    import importlib.util

    installed = Path(importlib.util.find_spec("evogym").origin).parent
    shutil.rmtree(overlay, ignore_errors=True)
    shutil.copytree(installed, overlay / "evogym", ignore=shutil.ignore_patterns("__pycache__"))
    for old in (overlay / "evogym").glob("simulator_cpp*.so"):
        old.unlink()
    shutil.copyfile(so[0], overlay / "evogym" / so[0].name)
    (out / "stamp").write_text(stamp)
    return overlay


def _worker(task: str, size: int, bodies: int, steps: int, seed: int) -> None:
    """Step the bodies in this process's (profiling) build and print the counters as JSON."""
    import warnings

    import gymnasium  # noqa: F401  (before the warning filter: it installs its own on import)
    import numpy as np

    warnings.filterwarnings("ignore")
    import evogym.simulator_cpp as cpp

    from autorobotist.design import sample_body
    from autorobotist.tasks import make_env

    fn = ctypes.CDLL(cpp.__file__).autorobotist_fs_profile
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_ulonglong), ctypes.c_int]
    t = (ctypes.c_double * len(TIMERS))()
    n = (ctypes.c_ulonglong * len(COUNTS))()
    if fn(t, n, 1) != len(TIMERS) * 1000 + len(COUNTS):
        raise SystemExit("the profiling build's counters do not match this script's TIMERS / COUNTS")
    step_cpu = 0.0
    log = io.StringIO()
    for k in range(bodies):
        body = sample_body(size, np.random.default_rng([seed, size, k]))
        env = make_env(task, size, body)
        rng = np.random.default_rng(seed + k)
        low, high, shape = env.action_space.low, env.action_space.high, env.action_space.shape
        with contextlib.redirect_stdout(log):
            env.reset(seed=seed)
            for _ in range(steps):
                action = rng.uniform(low, high, shape)
                t0 = time.process_time()
                _, _, terminated, truncated, _ = env.step(action)
                step_cpu += time.process_time() - t0
                if terminated or truncated:
                    env.reset()
        env.close()
    fn(t, n, 0)
    print(json.dumps({"timers": dict(zip(TIMERS, list(t), strict=True)),
                      "counts": dict(zip(COUNTS, list(n), strict=True)),
                      "step_cpu_s": step_cpu, "env_steps": bodies * steps,
                      "build": cpp.AUTOROBOTIST_SIMULATOR_BUILD}))


def measure(overlay: Path, task: str, size: int, bodies: int, steps: int, seed: int) -> dict:
    env = dict(os.environ, AUTOROBOTIST_SIMULATOR="patched", OMP_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([str(overlay), str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run(["nice", sys.executable, __file__, "--worker", task, str(size), str(bodies), str(steps),
                           str(seed)], env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"worker {task} {size}x{size} failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def rows_of(res: dict, task: str, size: int) -> list[dict]:
    """One row per count, phase and floor part; per substep (timers: over the timed / logged substeps)."""
    c, t = res["counts"], res["timers"]
    substeps, timed, runs = c["substeps"], c["timed"], max(1, c["floor_runs"])
    rows = []
    for name in COUNTS[2:-1]:
        rows.append({"kind": "count", "phase": name, "per_substep": c[name] / substeps})
    physics = sum(t[p] for p in PHASES) / timed * 1e6
    for name in PHASES:
        us = t[name] / timed * 1e6
        rows.append({"kind": "phase", "phase": name, "us_per_substep": us, "share_of_physics": us / physics})
    step_us = res["step_cpu_s"] / res["env_steps"] * 1e6
    rows.append({"kind": "phase", "phase": "physics", "us_per_substep": physics,
                 "us_per_env_step": physics * substeps / res["env_steps"], "env_step_cpu_us": step_us})
    floor = sum(t[f] for f in FLOORS) / runs * 1e6
    for name in FLOORS:
        rows.append({"kind": "floor", "phase": name.removeprefix("floor_"), "us_per_substep": t[name] / runs * 1e6})
    rows.append({"kind": "floor", "phase": "total", "us_per_substep": floor, "physics_over_floor": physics / floor})
    for r in rows:
        r.update(task=task, size=size, substeps=substeps, build=res["build"])
    return rows


def shared_row(fields: dict, **stamp: Any) -> dict:
    """One measurement (``kind``, settings and figures) as a shared-format row (``bench/_results.make_row``):
    ``what`` its kind, ``params`` its :data:`PARAMS` fields, ``figures`` the others; ``stamp`` (commit, CPU,
    load) overrides the row's own."""
    from _results import make_row

    rest = dict(fields)
    kind = rest.pop("kind")
    params = {k: rest.pop(k) for k in PARAMS if k in rest}
    return make_row(kind, params, rest, **stamp)


def report() -> str:
    """The body of this benchmark's RESULTS.md section from the newest row per (build, task, size, kind, phase)."""
    sys.path.insert(0, str(HERE))
    from _results import flat_row, read_jsonl

    newest: dict[tuple[str, str, int, str, str], dict] = {}
    order: dict[str, int] = {}
    for row in map(flat_row, read_jsonl(DATA)):
        order.setdefault(row["build"], len(order))
        newest[(row["build"], row["task"], int(row["size"]), row["what"], row["phase"])] = row
    cells = sorted({(k[0], k[1], k[2]) for k in newest}, key=lambda c: (c[2], c[1], order[c[0]]))
    lines = [
        "A profiling build of the patched simulator (`-DFS_PROFILE`: timers around each phase of a substep, "
        "work counts, and the *floor*: the substep's arithmetic replayed in the same order on flat arrays; "
        "see the script's docstring). Rows in `bench/data/sim-floor.jsonl`; per substep (30 per env step); "
        "thread CPU µs (the floor: the fastest of three replays; each phase timer includes one clock read), on a "
        "shared machine (load in the last column): compare within a row. Rows of different builds were measured "
        "at different times (the floor's own code is the same in every build): compare their physics / floor, "
        "not their µs.", "",
        "Work per substep:", "",
        "| build | task | grid | points (compact / M+F / M) | springs (stages 1-2 / 3-4) | node pairs "
        "| voxel pair tests | point tests | contacts | ground evals |",
        "|---|---|---|---|---|---:|---:|---:|---:|---:|",
    ]
    def value(build: str, task: str, size: int, kind: str, phase: str, field: str) -> float:
        return float(newest.get((build, task, size, kind, phase), {}).get(field, float("nan")))

    for build, task, size in cells:
        def g(p: str, build: str = build, task: str = task, size: int = size) -> float:
            return value(build, task, size, "count", p, "per_substep")

        lines.append(f"| {build} | {task} | {size}×{size} | {g('points'):.0f} ({g('compact_points'):.0f} / "
                     f"{g('points_m_f'):.0f} / {g('points_m'):.0f}) | {g('springs_12'):.0f} / {g('springs_34'):.0f} "
                     f"| {g('node_pairs'):.0f} "
                     f"| {g('voxel_pair_tests'):.0f} | {g('point_tests'):.0f} | {g('contacts'):.1f} "
                     f"| {g('ground_evals'):.1f} |")
    lines += ["", "Time per substep (µs) by phase, and the floor:", "",
              "| build | task | grid | " + " | ".join(PHASES)
              + " | physics | floor (springs+broad+narrow+contacts+refit) "
              "| physics / floor | env step CPU µs | commit, CPU, load |",
              "|---|---|---|" + "---:|" * (len(PHASES) + 4) + "---|"]
    for build, task, size in cells:
        tot = newest.get((build, task, size, "floor", "total"), {})
        phys = newest.get((build, task, size, "phase", "physics"), {})
        if not phys or not tot:
            continue
        parts = "+".join(f"{value(build, task, size, 'floor', f.removeprefix('floor_'), 'us_per_substep'):.2f}"
                         for f in FLOORS)
        lines.append(f"| {build} | {task} | {size}×{size} | " + " | ".join(
            f"{value(build, task, size, 'phase', p, 'us_per_substep'):.2f}" for p in PHASES)
                     + f" | {phys['us_per_substep']:.2f} | {tot['us_per_substep']:.2f} ({parts}) "
                     f"| **{tot['physics_over_floor']:.2f}×** | {phys['env_step_cpu_us']:.0f} "
                     f"| {phys['commit']}, {phys['cpu']}, {phys['load']:.1f} |")
    return "\n".join(lines)



def write_report() -> None:
    """Rewrite this benchmark's section of the page (``python bench/run.py report`` rewrites the whole page)."""
    sys.path.insert(0, str(HERE))
    from _results import write_section

    write_section(RESULTS, SECTION, report())


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        task, size, bodies, steps, seed = argv[1], int(argv[2]), int(argv[3]), int(argv[4]), int(argv[5])
        _worker(task, size, bodies, steps, seed)
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", help="tasks (default: the five cells measured by default, see below)")
    ap.add_argument("--sizes", nargs="+", type=int, default=[5, 10])
    ap.add_argument("--steps", type=int, default=300, help="env steps per body (default 300)")
    ap.add_argument("--bodies", type=int, default=3, help="random bodies per task and size (default 3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--report-only", action="store_true", help="rewrite the RESULTS.md section from the data only")
    args = ap.parse_args(argv)
    if args.report_only:
        write_report()
        return 0
    sys.path.insert(0, str(HERE))
    from _results import append_rows, cpu_model, flat_row, load_average, read_jsonl

    cells = [(t, s) for t in args.tasks for s in args.sizes] if args.tasks else list(DEFAULT_CELLS)
    physics_id = _apply_module().simulator_build()
    cpu = cpu_model()
    done = {(r["task"], int(r["size"])) for r in map(flat_row, read_jsonl(DATA))
            if r.get("build") == physics_id and r.get("cpu") == cpu and r.get("steps") == args.steps}
    overlay = build_profiling()
    for task, size in cells:
        if (task, size) in done:
            print(f"{task} {size}x{size}: rows present, skipped", file=sys.stderr)
            continue
        load = load_average()
        res = measure(overlay, task, size, args.bodies, args.steps, args.seed)
        settings = {"bodies": args.bodies, "steps": args.steps, "seed": args.seed}
        rows = rows_of(res, task, size)
        append_rows(DATA, [shared_row({**settings, **r}, commit=_commit(), cpu=cpu, load=round(load, 2))
                           for r in rows])
        tot = next(r for r in rows if r["kind"] == "floor" and r["phase"] == "total")
        phys = next(r for r in rows if r["phase"] == "physics")
        print(f"{task} {size}x{size}: physics {phys['us_per_substep']:.2f} us/substep, floor "
              f"{tot['us_per_substep']:.2f} ({tot['physics_over_floor']:.2f}x), load {load:.1f}", file=sys.stderr)
    write_report()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
