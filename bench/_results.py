"""Shared helpers of the benchmarks and the studies (bench/, studies/): the shared row format, the side-by-side
worker process, the machine line, one section of a results page, rank statistics."""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from autorobotist.evaluation.protocols.base import cpu_model  # the CPU name evaluation records use

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np


def git_commit(root: Path | None = None) -> str:
    """The short commit of the checkout holding ``root`` (default: this folder's), ``"unknown"`` outside git."""
    where = root if root is not None else Path(__file__).resolve().parent
    try:
        return subprocess.run(["git", "-C", str(where), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def load_average() -> float:
    """One-minute load average (NaN where unavailable)."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return float("nan")


def machine_line() -> str:
    """Date, CPU model, core count and load average, for the head of a results section."""
    date = subprocess.run(["date", "-u"], capture_output=True, text=True).stdout.strip()
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return f"{date}; {cpu_model()}, {os.cpu_count()} cores; load average {load}"


ROW_FIELDS = ("what", "params", "commit", "cpu", "load", "time", "figures")
"""The fields every data row under bench/data and studies/data shares (a script adds its own next to them)."""


def make_row(what: str, params: dict, figures: dict, **extra: object) -> dict:
    """One data row in the shared format: what was measured, its parameters, the checkout's commit, the
    CPU model, the one-minute load average, the time (UTC, ISO 8601) and the figures; ``extra`` fields after."""
    row = {"what": what, "params": params, "commit": git_commit(), "cpu": cpu_model(), "load": load_average(),
           "time": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"), "figures": figures}
    row.update(extra)
    return row


def append_row(path: Path, row: dict) -> dict:
    """Append ``row`` as one JSON line to ``path`` (created with its folder if missing); returns it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", encoding="utf-8") as f:
        f.write(json.dumps(row, ensure_ascii=False) + "\n")
    return row


def flat_row(row: dict) -> dict:
    """A shared-format row with its ``params`` and ``figures`` also at the top level, for readers that index
    one flat record."""
    return {**row, **row.get("params", {}), **row.get("figures", {})}


def run_stamp() -> str:
    """The id of one benchmark run (UTC, ISO 8601): every row the run appends carries it as ``run``."""
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


def append_rows(path: Path, rows: list[dict]) -> list[dict]:
    """Append ``rows`` (shared-format rows) to ``path``, one JSON line each; returns them."""
    for row in rows:
        append_row(path, row)
    return rows


def runs(rows: list[dict]) -> dict[str, list[dict]]:
    """The rows grouped by the run that wrote them (``run``, else ``time``), in file order."""
    out: dict[str, list[dict]] = {}
    for row in rows:
        out.setdefault(str(row.get("run") or row.get("time")), []).append(row)
    return out


def newest_run(rows: list[dict]) -> list[dict]:
    """The rows of the run written last (the last group of :func:`runs`); none for no rows."""
    groups = list(runs(rows).values())
    return groups[-1] if groups else []


def newest_run_of(path: Path) -> tuple[list[dict], str]:
    """The rows of the newest run in the rows file ``path``, and a line naming the file and how many earlier
    runs it keeps (or saying it has no rows yet)."""
    rows = read_jsonl(path)
    n = len(runs(rows))
    if not n:
        return [], f"No rows yet in `bench/data/{path.name}`."
    earlier = f" ({n - 1} earlier run{'s' if n > 2 else ''} in the file)" if n > 1 else ""
    return newest_run(rows), f"From `bench/data/{path.name}`, its newest run{earlier}."


def stamp(row: dict) -> str:
    """What a row's figures are labelled with: commit, CPU, load and date ("not recorded" where the row has
    none), and "transcribed" for a row copied from a table rather than written by its benchmark."""
    def _load(x: object) -> str | None:
        return f"{x:.2f}" if isinstance(x, (int, float)) and x == x else None

    load = _load(row.get("load"))
    if load is not None and _load(row.get("load_end")) is not None:
        load = f"{load}–{_load(row['load_end'])}"
    parts = [f"commit {row['commit']}" if row.get("commit") else "commit not recorded",
             str(row.get("cpu") or "CPU not recorded"),
             f"load {load}" if load is not None else "load not recorded",
             str(row["time"])[:16].replace("T", " ") if row.get("time") else "date not recorded"]
    return ", ".join(parts) + (", transcribed" if row.get("transcribed") else "")


def markdown_table(head: list[str], body: list[list[str]]) -> str:
    """A markdown table: the header cells, then one line per list of cells."""
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    return "\n".join(lines + ["| " + " | ".join(cells) + " |" for cells in body])


def rows_table(rows: list[dict], columns: list[tuple[str, Callable[[dict], str]]]) -> str:
    """A markdown table of shared-format rows, one line each: a column per (head, cell of a row) pair, and
    the rows' :func:`stamp` — a line above the table when every row has the same one, else a last column."""
    stamps = [stamp(r) for r in rows]
    if len(set(stamps)) == 1:
        table = markdown_table([h for h, _ in columns], [[cell(r) for _, cell in columns] for r in rows])
        return f"Rows: {stamps[0]}.\n\n{table}"
    return markdown_table([h for h, _ in columns] + ["commit, CPU, load, date"],
                          [[cell(r) for _, cell in columns] + [s] for r, s in zip(rows, stamps, strict=True)])


class JsonWorker:
    """A child process that answers each JSON-line request with one JSON line: ``python SCRIPT --worker``
    with environment ``env`` (the benchmarks that time simulator builds side by side run one per build).
    Its first line, before any request, is its greeting (:attr:`greeting`: e.g. the build it loaded)."""

    def __init__(self, script: str | Path, env: dict[str, str], args: tuple[str, ...] = ("--worker",)):
        self.proc = subprocess.Popen([sys.executable, str(script), *args], env=env, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self.greeting = self.ask(None)

    def ask(self, req: dict | None) -> dict:
        """Send ``req`` (None: send nothing) and read the answer line."""
        assert self.proc.stdin is not None and self.proc.stdout is not None
        if req is not None:
            self.proc.stdin.write(json.dumps(req) + "\n")
            self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("benchmark worker died")
        return json.loads(line)

    def close(self) -> None:
        """End the worker (it stops at the end of its input) and wait for it."""
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait(timeout=60)


def serve_sim_requests(other: Callable[[dict], dict] | None = None) -> None:
    """The other end of :class:`JsonWorker` for the simulator benchmarks: pinned to one core, in the simulator
    build its environment selects, serve JSON-line requests on stdin, one JSON answer line each.

    The greeting names the build (``build``, ``patch``).  ``open``: a seeded random body's env of ``task`` and
    ``size`` (kept across ``run`` requests); ``run``: its next ``steps`` steps with seeded uniform random actions,
    process-CPU-timed (resets untimed), answering ``cpu``; ``close``: answers the unstable-simulation reports
    since ``open``; any other kind goes to ``other``.  The simulator's own C++ prints to fd 1 go to /dev/null.
    """
    import contextlib
    import io
    import time
    import warnings

    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # single-threaded BLAS
        os.environ.setdefault(var, "1")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    reply = os.fdopen(os.dup(1), "w")
    os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
    import gymnasium  # noqa: F401  (imported before the warning filter: it installs its own on import)
    import numpy as np

    warnings.filterwarnings("ignore")
    import evogym.simulator_cpp as cpp

    from autorobotist.design import sample_body
    from autorobotist.evaluation.simulator import simulator_build
    from autorobotist.tasks import make_env

    print(json.dumps({"build": simulator_build(), "patch": getattr(cpp, "AUTOROBOTIST_PATCH_ID", "stock")}),
          file=reply, flush=True)
    env = rng = low = high = shape = None
    log = io.StringIO()
    for line in sys.stdin:
        req = json.loads(line)
        if req["kind"] == "open":
            body = sample_body(req["size"], np.random.default_rng([req["seed"], req["size"], req["body"]]))
            env = make_env(req["task"], req["size"], body)
            rng = np.random.default_rng(req["seed"] + req["body"])
            low, high, shape = env.action_space.low, env.action_space.high, env.action_space.shape
            log = io.StringIO()
            with contextlib.redirect_stdout(log):
                env.reset(seed=req["seed"])
            out: dict = {}
        elif req["kind"] == "run":
            cpu = 0.0
            with contextlib.redirect_stdout(log):  # upstream prints "SIMULATION UNSTABLE"
                for _ in range(req["steps"]):
                    action = rng.uniform(low, high, shape)
                    t0 = time.process_time()
                    _, _, terminated, truncated, _ = env.step(action)
                    cpu += time.process_time() - t0
                    if terminated or truncated:
                        env.reset()
            out = {"cpu": cpu}
        elif req["kind"] == "close":
            env.close()
            out = {"unstable": log.getvalue().count("UNSTABLE")}
        elif other is not None:
            out = other(req)
        else:
            raise ValueError(f"unknown request kind {req['kind']!r}")
        print(json.dumps(out), file=reply, flush=True)


def write_section(path: Path, head: str, body: str) -> None:
    """Replace (or append) the section starting with ``head`` (a ``## `` line) in ``path``.

    On a generated page (bench/RESULTS.md or studies/RESULTS.md, written by ``python FOLDER/run.py report``) a
    section without data rows is also recorded in FOLDER/data/text-sections.md, so the next ``report`` keeps it."""
    from _pages import page_at  # bench/_pages.py, the pages' generator

    page = page_at(path)
    if page is not None:
        page.keep_text_section(head, body)
    text = path.read_text() if path.exists() else f"# {page.title if page else 'Results'}\n"
    section = f"{head}\n\n{body.rstrip()}\n"
    if head in text:
        start = text.index(head)
        nxt = text.find("\n## ", start + len(head))
        text = text[:start] + section + (text[nxt:] if nxt != -1 else "")
    else:
        text = text.rstrip() + "\n\n" + section
    path.write_text(text)


def run_report_parser(doc: str, what: str = "evaluations") -> tuple[argparse.ArgumentParser, Any]:
    """The command line of a script with data rows: ``run [--workers N] [--limit N]`` (the missing ``what``,
    each appended to the data file as it finishes) and ``report``; the sub-parsers object is returned too, for a
    script's own sub-commands.  :func:`run_then_report` carries the two out."""
    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help=f"run the missing {what}, appending each to the data file; then report")
    r.add_argument("--workers", type=int, default=1, help=f"{what} at once (default 1)")
    r.add_argument("--limit", type=int, default=None, help=f"run at most this many {what} (default: all missing)")
    sub.add_parser("report", help="rewrite the script's section of the page from the data file")
    return ap, sub


def run_then_report(args: argparse.Namespace, run: Callable[[int, int | None], None], report: Callable[[], str],
                    page: Path, head: str) -> None:
    """``run``: ``run(workers, limit)``; then (and for ``report``) the section ``head`` of ``page`` rewritten
    from the rows (``report()``) and printed."""
    if args.cmd == "run":
        run(args.workers, args.limit)
    text = report()
    write_section(page, head, text)
    print(text)


def ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n of a 1-D array; ties get their average rank."""
    import numpy as np

    order = np.argsort(x, kind="stable")
    out = np.empty(len(x))
    out[order] = np.arange(1, len(x) + 1)
    for v in np.unique(x):
        tie = x == v
        if tie.sum() > 1:
            out[tie] = out[tie].mean()
    return out


def spearman(a: list[float], b: list[float]) -> float:
    """Spearman's ρ (Pearson correlation of average ranks); NaN when either side is constant."""
    import numpy as np

    ra, rb = ranks(np.asarray(a, float)), ranks(np.asarray(b, float))
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def spearman_p_exact(a: list[float], b: list[float]) -> float:
    """Two-sided exact permutation p-value of Spearman's ρ (all n! orders of ``b``; n ≤ 9), NaN if undefined."""
    import itertools
    import math

    n = len(a)
    if n > 9:
        raise ValueError(f"exact p needs n <= 9, got {n}")
    rho = spearman(a, b)
    if math.isnan(rho):
        return float("nan")
    hits = total = 0
    for perm in itertools.permutations(b):
        r = spearman(a, list(perm))
        total += 1
        hits += (not math.isnan(r)) and abs(r) >= abs(rho) - 1e-12
    return hits / total


def read_jsonl(path: Path) -> list[dict]:
    """The records of a JSON-lines file (none if it does not exist); a torn last line is ignored."""
    import json

    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        if line.strip():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


# ---------------------------------------------------------------------------------------------
# Rank statistics over several groups (tasks) of bodies: pooled ρ, permutation p, bootstrap, screening
# ---------------------------------------------------------------------------------------------
def standardised_ranks(x: list[float] | np.ndarray) -> np.ndarray:
    """Average ranks of ``x`` centred to mean 0 and scaled to (population) standard deviation 1; all zeros
    when ``x`` is constant."""
    import numpy as np

    r = ranks(np.asarray(x, float))
    sd = r.std()
    return (r - r.mean()) / sd if sd > 0 else np.zeros(len(r))


def pooled_spearman(groups: list[tuple[list[float], list[float]]]) -> float:
    """Spearman ρ pooled over groups with ranks taken within each group.

    The Pearson correlation of the within-group standardised ranks of all bodies: it equals the mean of
    the per-group ρ weighted by group size (a constant group contributes zeros).  NaN when no group
    has varying values on both sides.
    """
    import numpy as np

    za = np.concatenate([standardised_ranks(a) for a, _ in groups]) if groups else np.zeros(0)
    zb = np.concatenate([standardised_ranks(b) for _, b in groups]) if groups else np.zeros(0)
    den = float(np.sqrt((za**2).sum() * (zb**2).sum()))
    return float((za * zb).sum() / den) if den > 0 else float("nan")


def pooled_permutation_p(groups: list[tuple[list[float], list[float]]], n_perm: int = 5000, seed: int = 0) -> float:
    """Two-sided Monte Carlo permutation p-value of :func:`pooled_spearman`: the second side is shuffled
    within each group (the null: no agreement inside any group); ``(hits + 1) / (n_perm + 1)``, seeded."""
    import math

    import numpy as np

    rho = pooled_spearman(groups)
    if math.isnan(rho):
        return float("nan")
    rng = np.random.default_rng(seed)
    za = [standardised_ranks(a) for a, _ in groups]
    zb = [standardised_ranks(b) for _, b in groups]
    den = float(np.sqrt(sum((z**2).sum() for z in za) * sum((z**2).sum() for z in zb)))
    hits = 0
    for _ in range(n_perm):
        r = sum(float((a * rng.permutation(b)).sum()) for a, b in zip(za, zb, strict=True)) / den
        hits += abs(r) >= abs(rho) - 1e-12
    return (hits + 1) / (n_perm + 1)


def bootstrap_ci(
    groups: list[list[list[float]]],
    stat: Callable[[list[list[list[float]]]], float],
    n_boot: int = 1000,
    seed: int = 0,
    level: float = 0.95,
) -> tuple[float, float, int]:
    """Percentile bootstrap interval of ``stat`` with bodies resampled with replacement within each group.

    ``groups`` is a list of groups, each a list of equal-length columns (one value per body); ``stat``
    gets the resampled groups in the same shape.  Returns (low, high, number of finite replicates); a
    replicate whose statistic is undefined (NaN, e.g. a resample of one repeated body) is dropped.
    Seeded: the same input and seed give the same interval.
    """
    import math

    import numpy as np

    rng = np.random.default_rng(seed)
    vals = []
    for _ in range(n_boot):
        sample = []
        for cols in groups:
            n = len(cols[0])
            idx = rng.integers(0, n, n)
            sample.append([[c[i] for i in idx] for c in cols])
        v = stat(sample)
        if not math.isnan(v):
            vals.append(v)
    if not vals:
        return float("nan"), float("nan"), 0
    lo, hi = np.quantile(vals, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi), len(vals)


def screen_resample(
    cheap: list[float], full: list[float], k: int, generation: int = 25, n_gen: int = 2000, seed: int = 0
) -> dict[str, float]:
    """What screening by ``cheap`` (keep the best ``k`` of a generation, then run the full protocol on
    those) keeps of the generation's top bodies by ``full``, estimated by resampling the panel.

    Each simulated generation draws ``generation`` bodies with replacement from the panel's bodies
    (index i has ``cheap[i]``, ``full[i]``); the screen keeps the ``k`` draws best by ``cheap`` (ties,
    e.g. copies of one body, broken at random).  Over the distinct bodies of the generation: ``best``
    is the fraction of generations whose best body by ``full`` survives the screen, ``top3`` the mean
    fraction of its top 3 distinct bodies that survive (generations with fewer than 3 distinct bodies
    skipped), ``lost`` the mean of (best ``full`` of the generation − best ``full`` kept).  Seeded.
    Limits: with n panel bodies a generation holds at most n distinct ones, so
    ``k / generation`` acts as the fraction of the panel kept, not as k distinct bodies.
    """
    import numpy as np

    c, f = np.asarray(cheap, float), np.asarray(full, float)
    if len(c) != len(f) or len(c) < 2:
        raise ValueError(f"screening needs two equal-length value lists of at least 2 bodies, got {len(c)}, {len(f)}")
    if not 1 <= k <= generation:
        raise ValueError(f"k must be in 1..{generation}, got {k}")
    rng = np.random.default_rng(seed)
    best = top3 = lost = 0.0
    n3 = 0
    for _ in range(n_gen):
        draws = rng.integers(0, len(c), generation)
        order = np.lexsort((rng.random(generation), -c[draws]))  # by cheap descending, random tie-break
        kept = set(draws[order[:k]].tolist())
        distinct = sorted(set(draws.tolist()), key=lambda i: -f[i])
        best += distinct[0] in kept
        lost += f[distinct[0]] - max(f[i] for i in kept)
        if len(distinct) >= 3:
            top3 += len(kept & set(distinct[:3])) / 3.0
            n3 += 1
    return {"best": best / n_gen, "top3": top3 / n3 if n3 else float("nan"), "lost": lost / n_gen}


def screen_gaussian(rho: float, k: int, generation: int = 25, n_gen: int = 20000, seed: int = 0) -> dict[str, float]:
    """The same screening question under a model: ``generation`` distinct bodies whose cheap and full
    fitness are bivariate normal with the Pearson correlation ``2 sin(π ρ / 6)`` that gives Spearman
    ``rho``; returns the fraction of generations whose best body by full survives the top-``k`` cheap
    screen (``best``) and the mean surviving fraction of the top 3 (``top3``).  Seeded."""
    import math

    import numpy as np

    if not -1.0 <= rho <= 1.0:
        raise ValueError(f"rho must be in [-1, 1], got {rho}")
    if not 1 <= k <= generation:
        raise ValueError(f"k must be in 1..{generation}, got {k}")
    r = 2.0 * math.sin(math.pi * rho / 6.0)
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n_gen, generation))
    y = r * x + math.sqrt(max(0.0, 1.0 - r * r)) * rng.standard_normal((n_gen, generation))
    kept = np.argsort(-x, axis=1)[:, :k]
    top = np.argsort(-y, axis=1)[:, :3]
    in_kept = (top[:, :, None] == kept[:, None, :]).any(axis=2)
    return {"best": float(in_kept[:, 0].mean()), "top3": float(in_kept.mean())}
