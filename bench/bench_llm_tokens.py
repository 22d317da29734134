"""How many tokens an agent run sends and receives, per operation and grid size: the data behind the
dry-run's token estimate and the "Using a real model" page.

Runs one offline agent run per grid size (``debug`` protocol: the prompts depend on the search, not on
the fitness protocol's cost) and reads its LLM records: per operation the calls per generation and the
mean and largest prompt and answer, in estimated tokens (``llm/base.py::estimate_tokens``, characters /
3).  The offline heuristic's answers are shorter than a model's (its reasoning fields are short), so the
answer sizes are a floor.  Writes one row per (size, operation) to ``bench/data/llm-tokens.jsonl`` and
the table the dry-run reads to ``src/autorobotist/experiment/llm_tokens.json``.

The rows are in the shared format (``bench/_results.make_row``): ``what`` ``llm-tokens``, ``params`` the
settings of :data:`PARAMS`, ``figures`` the calls and token sizes.  Every run (and ``--report-only``, which
measures nothing) rewrites the section "LLM tokens per operation" of ``bench/RESULTS.md`` from the data
rows: the newest row per (profile, size, operation).

Usage::

    .venv/bin/python bench/bench_llm_tokens.py [--budget N] [--sizes 5 10] [--task Walker-v0] [--report-only]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DATA = HERE / "data" / "llm-tokens.jsonl"
TABLE = ROOT / "src" / "autorobotist" / "experiment" / "llm_tokens.json"
PARAMS = ("task", "size", "operation", "budget", "protocol", "profile", "backend")
"""The fields of a row's ``params``: what identifies the measurement (the rest are its ``figures``)."""


def _commit() -> str:
    from _results import git_commit

    return git_commit(ROOT)


def measure(task: str, size: int, budget: int, out: Path, profile: str) -> list[dict]:
    from autorobotist.cli.main import main
    from autorobotist.llm.base import estimate_tokens
    from autorobotist.store import RunStore

    code = main(["run", "--task", task, "--size", str(size), "--method", "auto", "--llm", "offline",
                 "--profile", profile, "--protocol", "debug", "--budget", str(budget), "--executor", "inline",
                 "--no-cache", "--quiet", "--out", str(out)])
    if code != 0:
        raise SystemExit(f"the measuring run failed (exit {code})")
    with RunStore.open(out, readonly=True) as s:
        records = s.llm_records(with_generation=True)
        generations = s.n_generations()
    per: dict[str, list[tuple[int, int]]] = defaultdict(list)
    for r in records:
        per[str(r["operation"])].append((estimate_tokens(r["prompt"]), estimate_tokens(r["text"] or "")))
    rows = []
    for op, sizes in sorted(per.items()):
        prompts, answers = [p for p, _ in sizes], [a for _, a in sizes]
        rows.append({"task": task, "size": size, "operation": op, "budget": budget, "generations": generations,
                     "calls": len(sizes), "calls_per_generation": len(sizes) / max(1, generations),
                     "prompt_tokens_mean": sum(prompts) / len(prompts), "prompt_tokens_max": max(prompts),
                     "answer_tokens_mean": sum(answers) / len(answers), "answer_tokens_max": max(answers)})
    return rows


def shared_row(fields: dict, **stamp: object) -> dict:
    """One measurement's fields (settings and figures) as a shared-format row (``bench/_results.make_row``):
    ``params`` its :data:`PARAMS` fields, ``figures`` the others; ``stamp`` (e.g. the commit) overrides the
    row's own."""
    from _results import make_row

    rest = dict(fields)
    params = {k: rest.pop(k) for k in PARAMS if k in rest}
    return make_row("llm-tokens", params, rest, **stamp)


RESULTS = HERE / "RESULTS.md"
SECTION = "## LLM tokens per operation"


def report() -> str:
    """The body of this benchmark's RESULTS.md section from the newest data row of each (profile, size, operation)."""
    from _results import flat_row, read_jsonl

    newest: dict[tuple[str, int, str], dict] = {}
    for row in map(flat_row, read_jsonl(DATA)):
        newest[(str(row.get("profile", "auto+")), int(row["size"]), str(row["operation"]))] = row
    lines = ["Estimated tokens (characters / 3) of an offline agent run's prompts and answers, `debug` protocol, "
             "the paper's budget (`bench/bench_llm_tokens.py`; rows in `bench/data/llm-tokens.jsonl`; the "
             "offline answers are a floor for a model's). Profile `auto+` rows predate the profile field.", "",
             "| profile | grid | operation | calls / generation | prompt mean | prompt max | answer mean | answer max "
             "| task, commit, CPU, load |", "|---|---|---|---|---|---|---|---|---|"]
    for (profile, size, op), r in sorted(newest.items()):
        lines.append(f"| {profile} | {size}×{size} | {op} | {r['calls_per_generation']:.2f} | "
                     f"{r['prompt_tokens_mean']:,.0f} | {r['prompt_tokens_max']:,} | {r['answer_tokens_mean']:,.0f} | "
                     f"{r['answer_tokens_max']:,} | {r['task']}, {r['commit']}, {r['cpu']}, {r['load']:.1f} |")
    return "\n".join(lines)



def write_report() -> None:
    """Rewrite this benchmark's section of the page (``python bench/run.py report`` rewrites the whole page)."""
    sys.path.insert(0, str(HERE))
    from _results import write_section

    write_section(RESULTS, SECTION, report())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="Walker-v0")
    ap.add_argument("--sizes", type=int, nargs="+", default=[5, 10])
    ap.add_argument("--budget", type=int, default=None, help="evaluations per run (default: the paper's per size)")
    ap.add_argument("--profile", default="paper", choices=("paper", "auto+"),
                    help="agent profile measured (default: paper, the default of run --method auto)")
    ap.add_argument("--report-only", action="store_true", help="rewrite the RESULTS.md section from the data only")
    args = ap.parse_args()
    sys.path.insert(0, str(HERE))
    if args.report_only:
        write_report()
        return
    from _results import append_rows

    settings = {"backend": "offline heuristic (answers shorter than a model's)", "protocol": "debug",
                "profile": args.profile}
    now = shared_row(settings, commit=_commit())  # the table's stamp: the commit, CPU, load and time of the start
    stamp = {"commit": now["commit"], "cpu": now["cpu"], "load_1min": now["load"], "time": now["time"], **settings}
    table: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        from autorobotist.tasks import get_task

        for size in args.sizes:
            budget = args.budget or get_task(args.task).budget(size)
            rows = measure(args.task, size, budget, Path(tmp) / f"run{size}", args.profile)
            append_rows(DATA, [shared_row({**settings, **r}, commit=now["commit"]) for r in rows])
            table[str(size)] = {"budget": budget, "generations": rows[0]["generations"] if rows else 0}
            table[str(size)]["operations"] = {r["operation"]: {k: round(r[k], 2) for k in ("calls_per_generation",
                                                                             "prompt_tokens_mean",
                                                                             "prompt_tokens_max",
                                                                             "answer_tokens_mean",
                                                                             "answer_tokens_max")}
                                for r in rows}
            for r in rows:
                print(f"{size}x{size} {r['operation']:12s} {r['calls_per_generation']:5.2f}/gen  prompt "
                      f"{r['prompt_tokens_mean']:7.0f} (max {r['prompt_tokens_max']:6d})  answer "
                      f"{r['answer_tokens_mean']:6.0f} (max {r['answer_tokens_max']:5d})", file=sys.stderr)
    TABLE.write_text(json.dumps({"source": "bench/bench_llm_tokens.py", **stamp, "task": args.task,
                                 "sizes": table}, indent=1, sort_keys=True) + "\n")
    write_report()
    print(f"wrote {DATA}, {TABLE} and {RESULTS}", file=sys.stderr)


if __name__ == "__main__":
    main()
