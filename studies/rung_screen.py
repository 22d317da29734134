"""Rung screen: train every body of a generation to a rung, only the best k to the full `paper` budget.

Offline, from the fidelity panel's learning curves (``studies/data/fidelity-panel.jsonl``; no new PPO):
every ``paper`` run there (EvoGym 1.0's PPO, 1001 updates of 512 steps = 512,512 training steps,
evaluated every 50 updates; 9 task cells × 6 bodies × seeds 0 and 1) gives, for a rung of U updates,
the *rung fitness* (best evaluation after at most U updates, ``(U + 1) × 512`` steps) and the *full
fitness* (best over the whole run) of the same run.  A screened body that is promoted continues its
run from the rung (same seed, same learning-rate schedule, which is set by the full budget): its full
fitness is exactly the unscreened one, so screening changes only *which* bodies reach the full budget.

Generations: ``GENERATION`` = 25 draws with replacement (bootstrap) of panel bodies, seeded, each
body of a generation run on one PPO seed (0 or 1 at random; copies of a body share its run, as the
evaluation cache would).  *Pooled*: from all 54 panel bodies, with rung and full fitness z-scored
within their task cell (each over the cell's 12 runs, so a cell's ranks are unchanged and cells share
one scale; a mixed-task generation is an idealisation of a GA generation).  *Per cell*: from one
cell's 6 bodies (a generation is then about 4 copies of each body: k / 25 acts as the share of the
panel kept, coarsely, and the second seed compares the best of about 6 bodies).  The screen keeps
the k draws best by rung fitness (copies tie, broken at random).  Per (estimate, rung, k): how often
the generation's best run by full fitness survives, the mean surviving share of its top 5 distinct
runs, the mean full fitness lost (best of the generation − best kept, z units: within-cell standard
deviations), and the training-cost fraction of the screen ``(R n + (F − R) k) / (F n)`` when
promoted bodies continue from the rung (``(R n + F k) / (F n)`` if they were re-run from the start),
R = rung steps, F = full steps, n = 25; for the pooled rows, intervals over the panel's own sampling
(:func:`panel_bootstrap`).  Beside it, the noise floor: how often a second PPO seed (every body's
other seed) changes the generation's best body, and how far the best run's fitness falls on its
other seed (the upward bias of a reported maximum).  Per cell also the within-body seed spread
(``experiment/power.py::seed_spread``).

Every computed number is one row of ``studies/data/rung-screen.jsonl`` in bench/_results.py's shared
format: ``what`` the row's kind (``screen``, ``second-seed``, ``spread``), params its inputs (the panel file,
the panel data's digest :func:`panel_sha`, the estimate, rung, k, generations, seed, version), figures its
numbers, and the commit and time; a rerun skips the rows already there for the same panel data and inputs.
Every run (and ``--report-only``, which computes nothing) rewrites the section "Rung screen
(studies/rung_screen.py)" of ``studies/RESULTS.md`` from the rows.

Usage::

    .venv/bin/python studies/rung_screen.py [--n-gen 20000] [--report-only]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PANEL = HERE / "data" / "fidelity-panel.jsonl"
DATA = HERE / "data" / "rung-screen.jsonl"
RESULTS = HERE / "RESULTS.md"
sys.path.insert(0, str(HERE.parent / "bench"))  # the shared _results
sys.path.insert(0, str(HERE))
SECTION = "## Rung screen (studies/rung_screen.py)"
RUNGS = (50, 100, 250, 500, 750)
"""Rungs in PPO updates (evaluations happen every 50): 26k, 52k, 128k, 257k and 385k training steps."""
KS = (5, 8, 10)
GENERATION = 25
SEED = 36
N_GEN = 20_000
"""Generations simulated per pooled row (per cell: a fifth of it); the Monte Carlo standard error of a
survival share is then at most 0.004 (pooled) and 0.008 (per cell)."""
N_OUTER, N_GEN_OUTER = 200, 500
"""Panel bootstrap of the pooled rows (:func:`panel_bootstrap`): resampled panels, generations each."""
VERSION = 2
"""Of the computation: rows of another version are not reused."""
TOP = 5
DEFAULT_RUNG, DEFAULT_K = 250, 8
"""The setting the report's per-cell table shows (128k steps, k = 8)."""


# ---------------------------------------------------------------------------------------------
# The panel's runs
# ---------------------------------------------------------------------------------------------
@dataclass
class CellRuns:
    """One task cell's bodies with both `paper` seeds: curves and fitness per (body, seed)."""

    label: str
    hashes: list[str]
    curves: list[tuple[list[list[float]], list[list[float]]]]
    """Per body, the evaluation curves of seed 0 and seed 1 (``[update, return]`` pairs)."""
    full: np.ndarray
    """Full fitness, shape (bodies, 2): column s is seed s."""
    steps_per_update: int
    full_steps: int

    def rung(self, updates: int) -> np.ndarray:
        """Rung fitness after at most ``updates`` updates, shape (bodies, 2)."""
        return np.array([[rung_fitness(c, updates) for c in pair] for pair in self.curves])


def rung_fitness(curve: list[list[float]], updates: int) -> float:
    """Best evaluation of ``curve`` (``[update, return]`` pairs) at an update ≤ ``updates``."""
    vals = [ret for j, ret in curve if j <= updates]
    if not vals:
        raise ValueError(f"no evaluation at or before update {updates} (first at {curve[0][0] if curve else '—'})")
    return max(vals)


def panel_rows(path: Path | None = None) -> list[dict[str, Any]]:
    """The panel's rows (``path``: default :data:`PANEL`), flattened (``_results.flat_row``)."""
    from _results import flat_row, read_jsonl

    return [flat_row(r) for r in read_jsonl(PANEL if path is None else path)]


def load_cells(path: Path | None = None) -> list[CellRuns]:
    """The panel's cells (task, size) with every body that has `paper` seed 0 and seed 1 with curves
    (``path``: default :data:`PANEL`)."""
    runs: dict[tuple[str, int], dict[str, dict[int, dict[str, Any]]]] = {}
    for r in panel_rows(path):
        if r.get("protocol") != "paper" or r.get("fitness") is None or not r.get("eval_curve"):
            continue
        runs.setdefault((r["task"], r.get("size", 5)), {}).setdefault(r["hash"], {})[r["seed"]] = r
    cells = []
    for (task, size), bodies in runs.items():
        both = sorted(h for h, s in bodies.items() if 0 in s and 1 in s)
        if len(both) < 2:
            continue
        first = bodies[both[0]][0]
        spu = int(first["protocol_params"]["n_envs"]) * int(first["protocol_params"]["n_steps"])
        cells.append(CellRuns(f"{task} {size}×{size}", both,
                              [(bodies[h][0]["eval_curve"], bodies[h][1]["eval_curve"]) for h in both],
                              np.array([[bodies[h][0]["fitness"], bodies[h][1]["fitness"]] for h in both]),
                              spu, int(first["env_steps"])))
    return cells


def zscore(x: np.ndarray) -> np.ndarray:
    """``x`` (any shape) centred and scaled to population SD 1 over all its values; zeros if constant."""
    sd = float(x.std())
    return (x - x.mean()) / sd if sd > 0 else np.zeros_like(x, dtype=float)


# ---------------------------------------------------------------------------------------------
# Simulated generations
# ---------------------------------------------------------------------------------------------
def draws(n_bodies: int, n_gen: int, generation: int, rng: np.random.Generator,
          identity: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """(body index, seed, tie-break key), each shape (n_gen, generation).

    The seed is drawn per generation and panel body (``identity``, shape (n_bodies,): which panel body
    each row is; default all different), so every copy of a body in a generation has the same run: a
    repeated body is one evaluation (as with the evaluation cache) and a second seed flips all copies."""
    who = np.arange(n_bodies) if identity is None else identity
    body = rng.integers(0, n_bodies, (n_gen, generation))
    per_body = rng.integers(0, 2, (n_gen, int(who.max()) + 1))
    return body, np.take_along_axis(per_body, who[body], axis=1), rng.random((n_gen, generation))


def _order(key: np.ndarray, tie: np.ndarray) -> np.ndarray:
    """Per row, the column order by ``key`` descending, ties by ``tie``; shape of ``key``."""
    n, g = key.shape
    rows = np.repeat(np.arange(n), g)
    idx = np.lexsort((tie.ravel(), -key.ravel(), rows))
    return (idx % g).reshape(n, g)


def _first_occurrence(ids: np.ndarray) -> np.ndarray:
    """Per row, True where ``ids[i, j]`` differs from every ``ids[i, :j]``; shape of ``ids``."""
    same = ids[:, :, None] == ids[:, None, :]
    earlier = np.tril(np.ones((ids.shape[1], ids.shape[1]), bool), -1)
    return ~(same & earlier[None]).any(axis=2)


def screen(full: np.ndarray, rung: np.ndarray, k: int, d: tuple[np.ndarray, ...], top: int = TOP,
           identity: np.ndarray | None = None) -> dict[str, float]:
    """Survival of the generation's best run and top ``top`` under the top-``k`` rung screen.

    ``full``, ``rung``: shape (bodies, 2), z units; ``d``: :func:`draws`; ``identity``: shape (bodies,),
    which panel body each row is (default: all different).  A run is (body, seed); copies of a run in a
    generation tie and count once."""
    body, seed, tie = d
    g = body.shape[1]
    if not 1 <= k <= g:
        raise ValueError(f"k must be in 1..{g}, got {k}")
    ids = (body if identity is None else identity[body]) * 2 + seed
    f, p = full[body, seed], rung[body, seed]
    kept = np.take_along_axis(ids, _order(p, tie)[:, :k], axis=1)  # (n_gen, k)
    by_full = _order(f, tie)
    ids_f = np.take_along_axis(ids, by_full, axis=1)
    f_sorted = np.take_along_axis(f, by_full, axis=1)
    first = _first_occurrence(ids_f)
    is_kept = (ids_f[:, :, None] == kept[:, None, :]).any(axis=2)
    rank = np.cumsum(first, axis=1)
    top_mask = first & (rank <= top)
    has_top = rank[:, -1] >= top
    kept_f = np.where(is_kept, f_sorted, -np.inf).max(axis=1)
    return {"best_kept": float(is_kept[:, 0].mean()),
            "top_kept": float((top_mask & is_kept).sum(axis=1)[has_top].mean() / top) if has_top.any()
            else float("nan"),
            "lost_z": float((f_sorted[:, 0] - kept_f).mean()),
            "n_gen_top": int(has_top.sum())}


def second_seed(full: np.ndarray, d: tuple[np.ndarray, ...], top: int = TOP,
                identity: np.ndarray | None = None) -> dict[str, float]:
    """What a second PPO seed changes: every draw's other seed.  ``best_changes``: the share of
    generations whose best body (by full fitness) differs; ``top_overlap``: mean share of the top
    ``top`` distinct bodies that stay in the top ``top``; ``winner_drop_z``: mean full fitness of the
    best run on its other seed minus on its own (z units; negative: the reported maximum is biased up)."""
    body, seed, tie = d
    f, f2 = full[body, seed], full[body, 1 - seed]
    o1, o2 = _order(f, tie), _order(f2, tie)
    who = body if identity is None else identity[body]
    b1, b2 = np.take_along_axis(who, o1, axis=1), np.take_along_axis(who, o2, axis=1)

    def top_bodies(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        first = _first_occurrence(b)
        rank = np.cumsum(first, axis=1)
        return first & (rank <= top), rank[:, -1] >= top

    t1, ok1 = top_bodies(b1)
    t2, ok2 = top_bodies(b2)
    in2 = (b1[:, :, None] == np.where(t2, b2, -1)[:, None, :]).any(axis=2)
    ok = ok1 & ok2
    best_run = o1[:, 0]
    rows = np.arange(len(body))
    return {"best_changes": float((b1[:, 0] != b2[:, 0]).mean()),
            "top_overlap": float((t1 & in2).sum(axis=1)[ok].mean() / top) if ok.any() else float("nan"),
            "winner_drop_z": float((f2[rows, best_run] - f[rows, best_run]).mean())}


def cost_fraction(rung_steps: int, full_steps: int, k: int, n: int, restart: bool = False) -> float:
    """Training steps of the screen over those of training all ``n`` to the full budget: promoted
    bodies continue from the rung (``restart``: they are trained again from the start)."""
    extra = full_steps if restart else full_steps - rung_steps
    return (rung_steps * n + extra * k) / (full_steps * n)


def panel_bootstrap(cells: list[CellRuns], rung_updates: int, k: int, n_outer: int, n_gen: int,
                    rng: np.random.Generator) -> dict[str, tuple[float, float]]:
    """95% percentile intervals of the pooled numbers over the panel's own sampling: ``n_outer`` times,
    every cell's bodies are resampled with replacement (6 of 6), fitness z-scored again, and ``n_gen``
    generations simulated; ``loss_minus_second``: (1 − best kept) − (second seed changes best), paired
    (same resampled panel, same generations)."""
    vals: dict[str, list[float]] = {"best_kept": [], "top_kept": [], "lost_z": [], "best_changes": [],
                                    "loss_minus_second": []}
    for _ in range(n_outer):
        full, rung, ident, offset = [], [], [], 0
        for c in cells:
            idx = rng.integers(0, len(c.hashes), len(c.hashes))
            full.append(zscore(c.full[idx]))
            rung.append(zscore(c.rung(rung_updates)[idx]))
            ident.append(offset + idx)
            offset += len(c.hashes)
        f, r, who = np.concatenate(full), np.concatenate(rung), np.concatenate(ident)
        d = draws(len(f), n_gen, GENERATION, rng, identity=who)
        sc, ss = screen(f, r, k, d, identity=who), second_seed(f, d, identity=who)
        for key in ("best_kept", "top_kept", "lost_z"):
            vals[key].append(sc[key])
        vals["best_changes"].append(ss["best_changes"])
        vals["loss_minus_second"].append(1.0 - sc["best_kept"] - ss["best_changes"])
    return {key: (float(np.quantile(v, 0.025)), float(np.quantile(v, 0.975))) for key, v in vals.items()}


# ---------------------------------------------------------------------------------------------
# Rows
# ---------------------------------------------------------------------------------------------
EVALUATION_FIELDS = ("task", "size", "name", "kind", "hash", "body", "protocol", "protocol_params", "seed",
                     "fitness", "error", "wall_s", "cpu_s", "sim_cpu_s", "env_steps", "eval_curve", "best_update",
                     "versions", "cpu", "time")
"""The fields of a panel evaluation that :func:`panel_sha` covers, in its order."""
EVALUATION_NAMES = {"protocol_params": "params", "time": "date"}
"""The names :func:`panel_sha` gives those fields in an evaluation's record (the others keep theirs)."""


def panel_sha(path: Path | None = None) -> str:
    """The digest of the panel's data (``path``: default :data:`PANEL`): the first 16 hex digits of the sha256 of
    its evaluations, each one JSON line (``json.dumps``) of its record, the :data:`EVALUATION_FIELDS` that the
    row has, in that order, named by :data:`EVALUATION_NAMES`.  It names the measurements, whatever the layout
    of a row in the file (a row's ``what``, commit and load are not part of it)."""
    h = hashlib.sha256()
    for r in panel_rows(path):
        record = {EVALUATION_NAMES.get(k, k): r[k] for k in EVALUATION_FIELDS if k in r}
        h.update((json.dumps(record) + "\n").encode())
    return h.hexdigest()[:16]


INPUTS = ("data", "data_sha256", "version", "estimate", "estimate_index", "rung_updates", "k", "generation",
          "n_gen", "seed", "n_outer", "n_gen_outer")
"""A row's inputs, its params (those a kind has); its kind is its ``what``, its numbers its figures."""


def flat(row: dict[str, Any]) -> dict[str, Any]:
    """A row flattened (``_results.flat_row``) with its ``what`` also as ``kind``."""
    from _results import flat_row

    return {**flat_row(row), "kind": row["what"]}


def _key(row: dict[str, Any]) -> str:
    """A flat row's or planned row's identity: its inputs without the panel file's name."""
    keys = ("version", "data_sha256", "kind", "estimate", "rung_updates", "k", "generation", "n_gen", "seed",
            "n_outer", "n_gen_outer")
    return json.dumps([row.get(k) for k in keys])


def planned(cells: list[CellRuns], n_gen: int, sha: str) -> list[dict[str, Any]]:
    """The rows' inputs: per estimate (pooled, then each cell) the second-seed row, then (rung, k)."""
    base = {"version": VERSION, "data_sha256": sha, "generation": GENERATION, "seed": SEED}
    out = []
    for e, est in enumerate(["pooled", *[c.label for c in cells]]):
        ng = n_gen if est == "pooled" else n_gen // 5
        common = {**base, "estimate": est, "estimate_index": e, "n_gen": ng}
        outer = {"n_outer": N_OUTER, "n_gen_outer": N_GEN_OUTER} if est == "pooled" else {}
        out.append({**common, "kind": "second-seed", "rung_updates": None, "k": None})
        out += [{**common, **outer, "kind": "screen", "rung_updates": u, "k": k} for u in RUNGS for k in KS]
    out += [{**base, "kind": "spread", "estimate": c.label, "rung_updates": None, "k": None, "n_gen": None}
            for c in cells]
    return out


def compute(row: dict[str, Any], cells: list[CellRuns]) -> dict[str, Any]:
    """The numbers of one planned row."""
    from autorobotist.experiment.power import seed_spread, seeds_needed

    if row["kind"] == "spread":
        c = next(c for c in cells if c.label == row["estimate"])
        s = seed_spread([list(x) for x in c.full])
        level = float(np.abs(c.full).max())
        return {"bodies": s.n_bodies, "evaluations": s.n_evaluations, "pooled_sd": s.pooled_sd, "df": s.df,
                "relative_range": s.relative_range, "cell_sd": float(c.full.std()), "top_level": level,
                "sd_over_cell_sd": s.pooled_sd / float(c.full.std()) if c.full.std() > 0 else None,
                "seeds_for_10pct_of_top": seeds_needed(0.1 * level, s.pooled_sd) if level > 0 else None}
    pool = cells if row["estimate"] == "pooled" else [c for c in cells if c.label == row["estimate"]]
    full = np.concatenate([zscore(c.full) for c in pool])
    rng = np.random.default_rng([SEED, row["estimate_index"]])  # the same generations for every row of an estimate
    d = draws(len(full), row["n_gen"], row["generation"], rng)
    if row["kind"] == "second-seed":
        return {"bodies": len(full), **second_seed(full, d)}
    u = row["rung_updates"]
    rung = np.concatenate([zscore(c.rung(u)) for c in pool])
    rs, fs = (u + 1) * pool[0].steps_per_update, pool[0].full_steps
    out = {"bodies": len(full), "rung_steps": rs, "full_steps": fs, **screen(full, rung, row["k"], d),
           "cost_continue": cost_fraction(rs, fs, row["k"], row["generation"]),
           "cost_restart": cost_fraction(rs, fs, row["k"], row["generation"], restart=True)}
    if row.get("n_outer"):
        ci = panel_bootstrap(pool, u, row["k"], row["n_outer"], row["n_gen_outer"],
                             np.random.default_rng([SEED, 1000 + row["estimate_index"]]))
        out["ci"] = ci
    return out


def read_rows(path: Path | None = None) -> list[dict[str, Any]]:
    """The rows of ``path`` (default :data:`DATA`), flattened (:func:`flat`); none if it does not exist."""
    from _results import read_jsonl

    return [flat(r) for r in read_jsonl(DATA if path is None else path)]


def run(n_gen: int) -> int:
    from _results import append_row, make_row

    cells = load_cells()
    sha = panel_sha()
    have = {_key(r) for r in read_rows()}
    todo = [r for r in planned(cells, n_gen, sha) if _key(r) not in have]
    data = str(PANEL.relative_to(ROOT))
    for r in todo:
        params = {k: v for k, v in {"data": data, **r}.items() if k in INPUTS}
        append_row(DATA, make_row(r["kind"], params, compute(r, cells)))
    return len(todo)


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------
def current(rows: list[dict[str, Any]], sha: str) -> dict[str, dict[str, Any]]:
    """The newest row per key among those of this version and data file."""
    out: dict[str, dict[str, Any]] = {}
    for r in rows:
        if r.get("version") == VERSION and r.get("data_sha256") == sha:
            out[_key(r)] = r
    return out


def recommendation(pooled: dict[tuple[int, int], dict[str, Any]], second: dict[str, Any]) -> tuple[int, int] | None:
    """The cheapest (rung, k) (by continue cost) that demonstrably loses the generation's best run less often
    than a second PPO seed changes the best body (the panel interval of the difference lies below 0) and keeps
    at least as much of the top 5 as a second seed does (point estimates); None when none does."""
    ok = [(r["cost_continue"], u, k) for (u, k), r in pooled.items()
          if (r.get("ci") or {}).get("loss_minus_second", (0.0, 0.0))[1] < 0.0
          and r["top_kept"] >= second["top_overlap"]]
    return (min(ok)[1], min(ok)[2]) if ok else None


def _ci(r: dict[str, Any], key: str) -> str:
    ci = (r.get("ci") or {}).get(key)
    return f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else ""


def report() -> str:
    sha = panel_sha()
    rows = list(current(read_rows(), sha).values())
    if not rows:
        return "No rows for the current panel data yet: run `studies/rung_screen.py`."
    screen_rows = [r for r in rows if r["kind"] == "screen"]
    pooled = {(r["rung_updates"], r["k"]): r for r in screen_rows if r["estimate"] == "pooled"}
    seconds = {r["estimate"]: r for r in rows if r["kind"] == "second-seed"}
    spreads = [r for r in rows if r["kind"] == "spread"]
    cells = [e for e in seconds if e != "pooled"]
    sp = seconds.get("pooled")
    commits = sorted({r["commit"] for r in rows})
    lines = [f"From `{PANEL.relative_to(ROOT)}` (data sha256 {sha}), rows in `studies/data/rung-screen.jsonl` "
             f"(commit {', '.join(commits)}). Protocol `paper` (EvoGym 1.0's PPO, 1001 updates = 512,512 training "
             "steps, evaluated every 50 updates), seeds 0 and 1 of every panel body: "
             f"{len(cells)} task cells, {sum(r['bodies'] for r in spreads)} bodies. Rung fitness: the best "
             "evaluation at or before the rung, from the same run's curve. A promoted body continues its run from "
             "the rung, so its full fitness is the unscreened one; cost = training steps of the screen / "
             "training all 25 to the full budget, continuing (restarting promoted bodies from scratch in "
             "brackets). Generations: 25 bodies drawn with replacement, seed "
             f"{SEED}, each body on PPO seed 0 or 1 at random (copies of a body share its run; the second seed "
             "flips every body's seed); *pooled*: from all panel bodies, fitness z-scored within each cell; "
             "*per cell*: from one cell's 6 bodies (about 4 copies of each: coarse, and its second seed compares "
             "the best of about 6 bodies). Best kept: share of generations whose best run "
             f"by full fitness survives the screen; top-{TOP} kept: mean surviving share of its top {TOP} distinct "
             "runs; lost: mean (best full − best kept full) in within-cell SDs.", ""]
    if sp is not None:
        lines += [f"Noise floor (pooled, {sp['n_gen']:,} generations): a second PPO seed changes the generation's "
                  f"best body in **{sp['best_changes']:.2f}** of generations and keeps "
                  f"{sp['top_overlap']:.2f} of its top {TOP}; the best run's fitness on its other seed is "
                  f"{sp['winner_drop_z']:+.2f} within-cell SDs from its reported value (the maximum of noisy "
                  "single-seed values is biased upward).", ""]
    if pooled:
        r0 = next(iter(pooled.values()))
        lines += [f"### Pooled ({r0['n_gen']:,} generations per row)", "",
                  "In brackets: 95% intervals over the panel's own sampling (every cell's 6 bodies resampled with "
                  f"replacement, {r0.get('n_outer', 0)} times, {r0.get('n_gen_outer', 0)} generations each); "
                  "*loses best − second seed*: (1 − best kept) − (second seed changes the best body), paired.", "",
                  "| rung (updates, steps) | k | best kept | loses best − second seed | top-5 kept | lost (SD) | "
                  "cost: continue (restart) |", "|---|---:|---:|---:|---:|---:|---:|"]
    for (u, k), r in sorted(pooled.items()):
        diff = 1 - r["best_kept"] - sp["best_changes"] if sp is not None else float("nan")
        lines.append(f"| {u}, {r['rung_steps'] / 1000:.0f}k | {k} | {r['best_kept']:.2f}{_ci(r, 'best_kept')} | "
                     f"{diff:+.2f}{_ci(r, 'loss_minus_second')} | {r['top_kept']:.2f}{_ci(r, 'top_kept')} | "
                     f"{r['lost_z']:.2f}{_ci(r, 'lost_z')} | {r['cost_continue']:.2f} ({r['cost_restart']:.2f}) |")
    cell_rows = {(r["estimate"], r["rung_updates"], r["k"]): r for r in screen_rows if r["estimate"] != "pooled"}
    if cells:
        lines += ["", "### Per cell, mean over cells", "",
                  "| rung (updates) | k | best kept | top-5 kept | lost (SD) |", "|---|---:|---:|---:|---:|"]
        for u in RUNGS:
            for k in KS:
                rs = [cell_rows[(c, u, k)] for c in cells if (c, u, k) in cell_rows]
                if rs:
                    lines.append(f"| {u} | {k} | {np.mean([r['best_kept'] for r in rs]):.2f} | "
                                 f"{np.mean([r['top_kept'] for r in rs]):.2f} | "
                                 f"{np.mean([r['lost_z'] for r in rs]):.2f} |")
        lines += ["", f"### Per cell at rung {DEFAULT_RUNG} updates, k = {DEFAULT_K}", "",
                  "| cell | best kept | top-5 kept | lost (SD) | second seed changes best | within-body seed SD "
                  "(task units) | ÷ cell SD | relative range (median) | seeds per body for 10% of the top |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        by_cell = {r["estimate"]: r for r in spreads}
        for c in cells:
            r, s2, s = cell_rows.get((c, DEFAULT_RUNG, DEFAULT_K)), seconds[c], by_cell.get(c)
            if r is None or s is None:
                continue
            ratio = "—" if s["sd_over_cell_sd"] is None else f"{s['sd_over_cell_sd']:.2f}"
            lines.append(f"| {c} | {r['best_kept']:.2f} | {r['top_kept']:.2f} | {r['lost_z']:.2f} | "
                         f"{s2['best_changes']:.2f} | {s['pooled_sd']:.3f} | {ratio} | {s['relative_range']:.2f} | "
                         f"{s['seeds_for_10pct_of_top'] or '—'} |")
        lines += ["", "Within-body seed SD: pooled over the cell's bodies (2 seeds each, "
                  "`experiment/power.py::seed_spread`); seeds per body for 10% of the top: PPO seeds per body "
                  "to tell apart two bodies whose true fitness differs by 10% of the cell's best |fitness|, "
                  "alpha 0.05, power 0.8 (`seeds_needed`)."]
    if sp is not None and pooled:
        rec = recommendation(pooled, sp)
        lines += ["", "### Recommendation", ""]
        if rec is None:
            lines.append(f"No (rung, k) loses the best run demonstrably less often than a second seed changes the "
                         f"best body ({sp['best_changes']:.2f}; panel interval of the difference below 0) while "
                         f"keeping as much of the top {TOP} ({sp['top_overlap']:.2f}): the screen stays off by "
                         "default.")
        else:
            r = pooled[rec]
            lo, hi = r["ci"]["loss_minus_second"]
            lines.append(f"Cheapest setting whose rate of losing the generation's best run is below the rate at which "
                         f"a second PPO seed changes the best body ({sp['best_changes']:.2f}), with the panel "
                         f"interval of the difference below 0, and that keeps at least as much of the top {TOP} as "
                         f"a second seed ({sp['top_overlap']:.2f}): rung {rec[0]} updates "
                         f"({r['rung_steps'] / 1000:.0f}k steps), k = {rec[1]}. It keeps the best run in "
                         f"{r['best_kept']:.2f}{_ci(r, 'best_kept')} of generations (difference to the second seed "
                         f"{1 - r['best_kept'] - sp['best_changes']:+.2f} [{lo:.2f}, {hi:.2f}]), {r['top_kept']:.2f} "
                         f"of the top {TOP}, loses {r['lost_z']:.2f} within-cell SD on average (a second seed moves "
                         f"the best run by {sp['winner_drop_z']:+.2f}), at {r['cost_continue']:.2f} of the training "
                         f"cost ({r['cost_restart']:.2f} if promoted bodies restart). So the screen does not lose "
                         "the best body more often than seed noise already changes it; it still stays off by "
                         "default: the panel is 6 bodies per cell (cells differ widely, above), and a screened "
                         "search selects among bodies known only at the rung, which this offline analysis does "
                         "not measure. This is the setting to try first.")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-gen", type=int, default=N_GEN, help="generations per pooled row (per cell: a fifth)")
    ap.add_argument("--report-only", action="store_true", help="rewrite the RESULTS.md section from the rows only")
    args = ap.parse_args()
    from _results import write_section

    if not args.report_only:
        print(f"{run(args.n_gen)} rows computed", file=sys.stderr)
    text = report()
    write_section(RESULTS, SECTION, text)
    print(text)


if __name__ == "__main__":
    main()
