"""The cost model's calibration: its measured constants computed from benchmark rows.

``python bench/run.py calibrate`` reads the rows and writes ``src/autorobotist/experiment/calibration.json``,
which ``experiment/cost.py`` loads (the formula stays there).  Each constant records its value, unit, the
rows it came from, the rule that turned them into the value, and the CPUs, times and commits of those rows.
``--check`` writes nothing and fails when the shipped file differs from what the rows give.

The rows:

- ``bench/data/ppo-speed.jsonl`` (``bench/bench_ppo_speed.py``): the PPO loop's learner, env side and
  2-core terms (``learner`` rows) and the simulator per training step (``steps`` / ``marginal`` rows);
  rows in the shared format, read flat (``bench/_results.flat_row``; a row's ``what`` is its kind).
- ``bench/data/calibration-sources.jsonl``: the measurements that exist only as figures — tables of
  bench/RESULTS.md, or values derived by hand from rows with a rule the rows alone do not fix —
  transcribed once into the shared row format, each with a ``source`` field naming where it was read.

Values are rounded to the precision they are quoted at (half up, in decimal), and a value in µs becomes
seconds by decimal exponent (``78.9`` µs → ``78.9e-6``), so the file holds the same numbers as the decimal
figures it comes from.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _pages import write_or_check  # a generated file written, or compared with --check
from _results import flat_row  # a shared-format row with its params and figures at the top level
from _results import read_jsonl as read_rows  # the records of a JSON-lines file

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "bench" / "data"
PPO_SPEED = DATA / "ppo-speed.jsonl"
SOURCES = DATA / "calibration-sources.jsonl"
CALIBRATION = ROOT / "src" / "autorobotist" / "experiment" / "calibration.json"

TASK_ORDER = ("Walker-v0", "BridgeWalker-v0", "Balancer-v0", "Carrier-v0", "Climber-v0", "Jumper-v0", "Pusher-v0")
SIZES = (5, 10)
TRAIN_SIM_UNTIL = "2026-12-17T14:41"
"""The ``steps`` / ``marginal`` rows :data:`TRAIN_SIM_S_PER_STEP` takes: those written up to this time (UTC),
all on build ``fast-static-61716f0648b9``; later rows measured newer builds, which ``PHYSICS_GAIN`` relates."""




def rounded(x: float, places: int) -> Decimal:
    """``x`` rounded half up to ``places`` decimals (negative: tens, hundreds ...), as a decimal."""
    return Decimal(x).quantize(Decimal(1).scaleb(-places), rounding=ROUND_HALF_UP)


def micro(x_us: float, places: int) -> float:
    """Microseconds ``x_us`` rounded to ``places`` decimals, in seconds (decimal exponent, no float product)."""
    return float(f"{rounded(x_us, places)}e-6")


def learner_calibration(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The PPO loop's learner, env side and several-core terms from ``learner`` rows (µs per training step):
    per task and size the median of its 1-core rows' learner and env steps; per size the median over tasks
    of those learners and of every 1-core row's env side; and per size and learner kind (split / whole) over
    the 2-core rows, the median of the env steps' wall over half the task's 1-core env steps, less 1 (the
    lock-step share), and of the learner's wall less the task's 1-core learner.  Only the seeded random
    bodies' rows count (the median body the model prices; a sample body's rows, ``--body``, are left out)."""
    rows = [r for r in rows if r.get("body_name", "random") == "random"]
    one = [r for r in rows if r.get("cores", 1) == 1]
    tasks = sorted({(r["task"], r["size"]) for r in one})
    learner = {key: statistics.median(r["learner_us"] for r in one if (r["task"], r["size"]) == key) for key in tasks}
    env = {key: statistics.median(r["env_us"] for r in one if (r["task"], r["size"]) == key) for key in tasks}
    out: dict[str, Any] = {"learner_us": learner, "passes": {k: sum((r["task"], r["size"]) == k for r in one)
                                                              for k in tasks}}
    for size in sorted({s for _, s in tasks}):
        out.setdefault("learner_other_us", {})[size] = statistics.median(v for (_, s), v in learner.items()
                                                                         if s == size)
        out.setdefault("env_side_us", {})[size] = statistics.median(r["env_side_us"] for r in one if r["size"] == size)
        two = [r for r in rows if r.get("cores", 1) == 2 and r["size"] == size and (r["task"], size) in env]
        if two:  # the barrier and the transport do not depend on where the critic half runs: every 2-core row
            lock = [r["env_wall_us"] / (env[(r["task"], size)] / 2) - 1 for r in two]
            out.setdefault("lockstep", {})[size] = (statistics.median(lock), min(lock), max(lock), len(lock))
        for kind in ("split", "whole"):
            several = [r for r in two if bool(r.get("split_learner")) == (kind == "split")]
            if several:
                delta = [r["learner_wall_us"] - learner[(r["task"], size)] for r in several]
                ratio = [r["wall_us"] / (learner[(r["task"], size)] + env[(r["task"], size)]) for r in several]
                out.setdefault("several", {})[(kind, size)] = {
                    "learner_delta_us": statistics.median(delta), "learner_delta_range": (min(delta), max(delta)),
                    "wall_ratio": sorted((r["task"], x) for r, x in zip(several, ratio, strict=True))}
    return out


def _provenance(rows: list[dict[str, Any]], source: str, rule: str) -> dict[str, Any]:
    """Where a constant came from: the rows' file and selection, the rule, and the rows' CPUs, time span and
    commits (``time``, ``cpu``, ``commit``, where a row has them)."""
    times = sorted(str(r["time"]) for r in rows if r.get("time"))
    cpus = sorted({str(r["cpu"]) for r in rows if r.get("cpu")})
    commits = sorted({str(r["commit"]) for r in rows if r.get("commit")})
    out: dict[str, Any] = {"rows": source, "n_rows": len(rows), "rule": rule}
    if cpus:
        out["cpu"] = cpus
    if times:
        out["time"] = [times[0], times[-1]]
    if commits:
        out["commit"] = commits
    origins = sorted({r["source"] for r in rows if r.get("source")})
    if origins:
        out["source"] = origins
    return out


def _pair(per_size: dict[int, Any]) -> list[Any]:
    return [per_size[s] for s in SIZES]


def _source_rows(sources: list[dict[str, Any]], what: str) -> list[dict[str, Any]]:
    rows = [r for r in sources if r["what"] == what]
    if not rows:
        raise ValueError(f"bench/data/calibration-sources.jsonl has no {what!r} rows")
    return rows


def _per_task_size(rows: list[dict[str, Any]], figure: str, convert) -> dict[str, list[Any]]:
    """``{task: [value at 5×5, value at 10×10]}`` of one figure of per-task, per-size rows, in task order."""
    got = {(r["params"]["task"], r["params"]["size"]): convert(r["figures"][figure]) for r in rows}
    tasks = [t for t in TASK_ORDER if any(k[0] == t for k in got)]
    return {t: [got[(t, s)] for s in SIZES] for t in tasks}


def compute(ppo_rows: list[dict[str, Any]], sources: list[dict[str, Any]]) -> dict[str, Any]:
    """The calibration file's content from the rows (deterministic: the same rows give the same file);
    ``ppo_rows``: the shared-format rows of bench/data/ppo-speed.jsonl."""
    ppo_rows = [flat_row(r) for r in ppo_rows]
    src = "bench/data/calibration-sources.jsonl"
    c: dict[str, Any] = {}

    rows = _source_rows(sources, "sim-speed-stock")
    c["SIM_STEPS_PER_S"] = {
        "value": _per_task_size(rows, "steps_per_s_median", float),
        "unit": "env steps per second of one core, stock build; [5×5, 10×10] per task",
        **_provenance(rows, f"{src}, what = sim-speed-stock", "the median steps/s of the size's bodies, as measured")}

    rows = _source_rows(sources, "sim-speedup")
    c["PATCHED_SPEEDUP"] = {
        "value": _per_task_size(rows, "speedup_median", float),
        "unit": "patched / stock simulation speed; [5×5, 10×10] per task",
        **_provenance(rows, f"{src}, what = sim-speedup", "the median per-body ratio, as measured")}

    rows = _source_rows(sources, "upstream-python-step")
    c["UPSTREAM_STEP_PY_S"] = {
        "value": _per_task_size(rows, "python_step_us", lambda us: micro(us, 0)),
        "unit": "seconds per env step; [5×5, 10×10] per task",
        **_provenance(rows, f"{src}, what = upstream-python-step",
                      "the figure in µs as seconds; each row's note says whether it was measured or filled in")}

    steps = [r for r in ppo_rows if r["what"] in ("steps", "marginal") and r.get("voxels")
             and r["time"] <= TRAIN_SIM_UNTIL]
    voxels = _median_voxels(sources)
    train: dict[str, list[float]] = {}
    for task in TASK_ORDER:
        per = []
        for size in SIZES:
            scaled = [r["floor_us"] * voxels[size] / r["voxels"] for r in steps
                      if (r["task"], r["size"]) == (task, size)]
            if not scaled:
                raise ValueError(f"no steps / marginal rows for {task} {size}x{size} up to {TRAIN_SIM_UNTIL}")
            per.append(micro(statistics.median(scaled), 0))
        train[task] = per
    c["TRAIN_SIM_S_PER_STEP"] = {
        "value": train,
        "unit": "seconds of the patched C++ simulator per PPO training step of a median body, build "
                "fast-static-61716f0648b9; [5×5, 10×10] per task",
        **_provenance(steps, f"bench/data/ppo-speed.jsonl, kind = steps or marginal, with voxels, "
                             f"when <= {TRAIN_SIM_UNTIL}",
                      "per task and size the median of floor_us × MEDIAN_VOXELS / voxels, to 1 µs")}

    rows = _source_rows(sources, "physics-gain")
    c["PHYSICS_GAIN"] = {
        "value": _per_task_size(rows, "gain", float),
        "unit": "installed patched build's training floor / that of fast-static-61716f0648b9; [5×5, 10×10] per task",
        **_provenance(rows, f"{src}, what = physics-gain",
                      "the product of the floor-builds ratios, each the less favourable of the best-of-all ratio "
                      "and the median of the pairs' ratios, one above 1 taken as 1")}

    learner_rows = [r for r in ppo_rows if r["what"] == "learner"]
    cal = learner_calibration(learner_rows)
    used = [r for r in learner_rows if r.get("body_name", "random") == "random"]
    learner_src = "bench/data/ppo-speed.jsonl, kind = learner, body_name = random"
    c["ENV_SIDE_S_PER_STEP"] = {
        "value": _pair({s: micro(max(0.0, cal["env_side_us"][s]), 1) for s in SIZES}),
        "unit": "seconds per training step; [5×5, 10×10]",
        **_provenance([r for r in used if r.get("cores", 1) == 1], learner_src + ", cores = 1",
                      "per size the median of the rows' env_side_us (at least 0), to 0.1 µs")}

    rows = _source_rows(sources, "env-side-python")
    got = {r["params"]["size"]: micro(r["figures"]["env_side_us"], 0) for r in rows}
    c["ENV_SIDE_PY_S_PER_STEP"] = {
        "value": _pair(got), "unit": "seconds per training step, stock build; [5×5, 10×10]",
        **_provenance(rows, f"{src}, what = env-side-python", "the figure in µs as seconds")}

    learner = {}
    for task in TASK_ORDER:
        if all((task, s) in cal["learner_us"] for s in SIZES):
            learner[task] = [micro(cal["learner_us"][(task, s)], 1) for s in SIZES]
    c["LEARNER_S_PER_STEP"] = {
        "value": dict(sorted(learner.items())), "unit": "seconds per training step; [5×5, 10×10] per task",
        **_provenance([r for r in used if r.get("cores", 1) == 1], learner_src + ", cores = 1",
                      "per task and size the median of the rows' learner_us, to 0.1 µs")}

    two = [r for r in used if r.get("cores", 1) == 2]
    c["LOCKSTEP_SHARE"] = {
        "value": _pair({s: float(rounded(cal["lockstep"][s][0], 3)) for s in SIZES}),
        "unit": "fraction; [5×5, 10×10]",
        **_provenance(two, learner_src + ", cores = 2",
                      "per size the median of env_wall_us / (the task's 1-core env_us / 2) − 1, to 0.001")}
    c["MULTI_LEARNER_S_PER_STEP"] = {
        "value": {kind: _pair({s: micro(cal["several"][(kind, s)]["learner_delta_us"], 1) for s in SIZES})
                  for kind in ("split", "whole")},
        "unit": "seconds per training step; [5×5, 10×10] per learner kind (split: critic half in a helper)",
        **_provenance(two, learner_src + ", cores = 2",
                      "per size and kind the median of learner_wall_us − the task's 1-core learner_us, to 0.1 µs")}

    rows = _source_rows(sources, "median-voxels")
    c["MEDIAN_VOXELS"] = {
        "value": {str(s): v for s, v in sorted(voxels.items())}, "unit": "voxels, by grid side",
        **_provenance(rows, f"{src}, what = median-voxels", "the median voxel count of the draws, as measured")}

    rows = _source_rows(sources, "agent-llm-calls")
    other = {r["params"]["size"]: float(rounded(r["figures"]["llm_calls_per_generation"]
                                                - r["figures"]["propose_calls_per_generation"], 1)) for r in rows}
    c["OTHER_LLM_CALLS"] = {
        "value": {str(s): v for s, v in sorted(other.items())}, "unit": "LLM calls per generation, by grid side",
        **_provenance(rows, f"{src}, what = agent-llm-calls",
                      "LLM calls per generation less the Propose calls, to 0.1")}
    return {"generated_by": "python bench/run.py calibrate (bench/calibrate.py) from bench/data; do not edit",
            "constants": c}


def _median_voxels(sources: list[dict[str, Any]]) -> dict[int, int]:
    return {r["params"]["size"]: int(r["figures"]["voxels_median"]) for r in _source_rows(sources, "median-voxels")}


def render(calibration: dict[str, Any]) -> str:
    """The file's text: indented JSON with each list of numbers on one line."""
    text = json.dumps(calibration, indent=1, ensure_ascii=False)
    return re.sub(r"\[\s+([-+\d.e,\s]+?)\s+\]", lambda m: "[" + ", ".join(x.strip() for x in m.group(1).split(","))
                  + "]", text) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench/run.py calibrate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 when the shipped file is stale")
    ap.add_argument("--out", type=Path, default=CALIBRATION, help="where to write (default: the shipped file)")
    args = ap.parse_args(argv)
    text = render(compute(read_rows(PPO_SPEED), read_rows(SOURCES)))
    return write_or_check(args.out, text, args.check, "what the rows give")


if __name__ == "__main__":
    sys.exit(main())
