"""Agent fidelity measurements (the agent as the paper describes it): a source tree before a change vs now.

``corpus``: the parse corpus (tests/skills/parse_corpus.jsonl, answers in the shapes hosted models
  produce): share of answers whose meaning is clear that parse correctly, share of answers that would
  corrupt the library that are correctly refused.
``eq2``: how often eq. 2 (a targeted rule's running mean) fires in an offline run: calls of
  ``SkillLibrary.update_targeted_leaf`` per run and per rule, Path A children that named a rule.

Both run in this checkout and, with ``--before-src DIR`` (the ``src`` folder of a checkout of the
code before the change), in a subprocess on that code, side by side in one invocation.

Usage::

    .venv/bin/python studies/agent_fidelity.py corpus [--before-src /tmp/old/src] [--results studies/RESULTS.md]
    .venv/bin/python studies/agent_fidelity.py eq2 --budget 250 --seeds 0 1 2 [--before-src ...]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "bench"))  # the shared _results
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests" / "skills"))


def measure_corpus() -> dict:
    from parse_corpus import load_corpus, rates

    return rates(load_corpus())


def measure_eq2(budget: int, seeds: list[int], tasks: list[str]) -> dict:
    from autorobotist.evaluation import InlineExecutor
    from autorobotist.evaluation.protocols import make_protocol
    from autorobotist.run.runner import RunConfig, RunContext, start_run
    from autorobotist.skills.library import SkillLibrary
    from autorobotist.store import RunStore

    calls: list[tuple[str, str]] = []
    original = SkillLibrary.update_targeted_leaf

    def counting(self, skill, leaf_id, obs):  # type: ignore[no-untyped-def]
        calls.append((skill if isinstance(skill, str) else skill.skill_id, leaf_id))
        return original(self, skill, leaf_id, obs)

    SkillLibrary.update_targeted_leaf = counting  # type: ignore[method-assign]
    runs = []
    proto = make_protocol("debug")
    try:
        for task in tasks:
            for seed in seeds:
                calls.clear()
                with tempfile.TemporaryDirectory() as tmp:
                    cfg = RunConfig(task, 5, "auto", budget, "debug", proto.params(), seed, options={"llm": "offline"})
                    start_run(cfg, Path(tmp) / "run", executor=InlineExecutor(), progress=False, ctx=RunContext())
                    with RunStore.open(Path(tmp) / "run") as s:
                        recs = s.evaluations()
                    lib = SkillLibrary.load(Path(tmp) / "run" / "library.json")
                targeted = sum(1 for r in recs if r.origin == "llm" and r.meta.get("intended_leaf"))
                per_rule: dict[str, int] = {}
                for sid, leaf in calls:
                    per_rule[f"{sid}/{leaf}"] = per_rule.get(f"{sid}/{leaf}", 0) + 1
                leaves = sum(len(sk.leaves) for sk in lib.skills.values())
                clashes = 0  # claims held as both a positive and a negative rule of one skill (item 7)
                for sk in lib.skills.values():
                    pols: dict[str, set[str]] = {}
                    for lf in sk.leaves:
                        claim = "_".join(re.split(r"[\s\-_]+", lf.claim.strip().lower()))
                        pols.setdefault(claim, set()).add(lf.polarity)
                    clashes += sum(1 for v in pols.values() if len(v) == 2)
                folded = sum(1 for a in lib.audit if a.get("event") == "contradiction_resolved")
                runs.append({"task": task, "seed": seed, "updates": len(calls), "targeted_children": targeted,
                             "rules_updated": len(per_rule), "max_per_rule": max(per_rule.values(), default=0),
                             "leaves_at_end": leaves, "contradictions_at_end": clashes, "folded": folded,
                             "path_a_llm": sum(1 for r in recs if r.origin == "llm")})
    finally:
        SkillLibrary.update_targeted_leaf = original  # type: ignore[method-assign]
    return {"budget": budget, "runs": runs}


def _measure(kind: str, args: argparse.Namespace) -> dict:
    if kind == "corpus":
        return measure_corpus()
    return measure_eq2(args.budget, args.seeds, args.tasks)


def _before(kind: str, args: argparse.Namespace) -> dict | None:
    if not args.before_src:
        return None
    env = {**os.environ, "PYTHONPATH": str(Path(args.before_src).resolve())}
    cmd = [sys.executable, __file__, kind, "--json-only", "--budget", str(args.budget), "--seeds",
           *map(str, args.seeds), "--tasks", *args.tasks]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def corpus_section(after: dict, before: dict | None) -> str:
    def share(r: dict, kind: str) -> str:
        k = r[kind]
        return f"{k['passed']}/{k['n']} ({100 * k['share']:.0f}%)"

    lines = [f"Corpus: `tests/skills/parse_corpus.jsonl`, {after['n']} answers ({after['accept']['n']} whose meaning "
             f"is clear, {after['refuse']['n']} that would corrupt the library). Parsers called directly "
             "(no backend, no protocol). The corpus was written together with the normaliser, so it measures "
             "coverage of the listed shapes, not of any one model's output.", "",
             "| code | parsed correctly | correctly refused |", "|---|---:|---:|"]
    if before is not None:
        lines.append(f"| before (parse.py of the base commit) | {share(before, 'accept')} "
                     f"| {share(before, 'refuse')} |")
    lines.append(f"| after (this branch) | {share(after, 'accept')} | {share(after, 'refuse')} |")
    lines += ["", "Per answer shape (passed / answers):", "",
              "| shape | " + ("before | " if before else "") + "after |",
              "|---|" + ("---:|" if before else "") + "---:|"]
    for shape, v in after["by_shape"].items():
        b = before["by_shape"].get(shape) if before else None
        cells = [f"{b['passed']}/{b['n']}"] if before and b else (["—"] if before else [])
        cells.append(f"{v['passed']}/{v['n']}")
        lines.append(f"| {shape} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def eq2_section(after: dict, before: dict | None, args: argparse.Namespace) -> str:
    lines = [f"Offline backend, `debug` protocol, budget {after['budget']}, 5×5, seeds {args.seeds}. "
             "updates = calls of `SkillLibrary.update_targeted_leaf` (eq. 2 for a child that targeted a rule); "
             "targeted = Path A children whose answer named a rule (`intended_leaf_id`); "
             "rules = distinct rules updated at least once.", "",
             "contradictions = claims held as both a positive and a negative rule of one skill at the end; "
             "folded = `contradiction_resolved` events (item 7).", "",
             "| task | seed | code | targeted children | eq. 2 updates | rules updated | max updates of one rule "
             "| leaves at end | contradictions at end | folded |", "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    rows = []
    for label, res in (("before", before), ("after", after)):
        if res is None:
            continue
        for r in res["runs"]:
            rows.append((r["task"], r["seed"], label, r))
    rows.sort(key=lambda x: (x[0], x[1], x[2] != "before"))
    for task, seed, label, r in rows:
        lines.append(f"| {task} | {seed} | {label} | {r['targeted_children']} | {r['updates']} | {r['rules_updated']} "
                     f"| {r['max_per_rule']} | {r['leaves_at_end']} | {r['contradictions_at_end']} | {r['folded']} |")
    for label, res in (("before", before), ("after", after)):
        if res is None:
            continue
        t = sum(r["targeted_children"] for r in res["runs"])
        u = sum(r["updates"] for r in res["runs"])
        lines.append("")
        c = sum(r["contradictions_at_end"] for r in res["runs"])
        lines.append(f"{label}: {u} eq. 2 updates for {t} targeted children in all"
                     + (f" ({100 * u / t:.0f}%)" if t else "") + f"; {c} contradictory claims left at the end")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("kind", choices=("corpus", "eq2"))
    ap.add_argument("--budget", type=int, default=250)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--tasks", nargs="+", default=["Walker-v0", "Pusher-v0"])
    ap.add_argument("--before-src", default=None, metavar="DIR")
    ap.add_argument("--results", default=str(HERE / "RESULTS.md"))
    ap.add_argument("--json-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    after = _measure(args.kind, args)
    if args.json_only:
        print(json.dumps(after))
        return
    before = _before(args.kind, args)
    from _results import machine_line, write_section

    if args.kind == "corpus":
        head, body = "## Parse corpus (studies/agent_fidelity.py corpus)", corpus_section(after, before)
    else:
        head, body = "## Eq. 2 updates (studies/agent_fidelity.py eq2)", eq2_section(after, before, args)
    body = f"{machine_line()}\n\n{body}"
    print(body)
    write_section(Path(args.results), head, body)


if __name__ == "__main__":
    main()
