"""The Appendix C ablations (A1-A4) of the shipped ``ablations-pusher`` config at an affordable setting,
with what each ablation changes in what the agent sees and does.

The shipped config (Pusher-v0 5x5, full agent, A1 no Diagnose, A2 no Merge, A3 pure LLM, A4 no L2+L3,
GA) is run with every auto variant switched to ``--llm`` (default: the offline heuristic), the
``--protocol`` (default ``debug``: instant pseudo-fitness, not robot performance) and ``--budget``.
Besides the experiment's own variants table it reports, per variant, from the run stores:
propose prompts, L2 rule lines (``- leaf_id=``) and exact-parent history entries shown in them,
children that named a rule, Diagnose and Merge calls, Path A / Path B slots, and the leaves and
skills of the final library.

Usage: .venv/bin/python studies/ablations.py [--budget 500] [--seeds 0 1] [--protocol debug]
       [--out /tmp/ablations] [--results studies/RESULTS.md]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

import yaml

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "bench"))  # the shared _results
sys.path.insert(0, str(HERE))


def visibility(run_dir: Path) -> dict:
    """What the agent of one run saw and did (from its store and library)."""
    from autorobotist.skills.library import SkillLibrary
    from autorobotist.store import RunStore

    with RunStore.open(run_dir, readonly=True) as s:
        recs = s.llm_records()
        evals = s.evaluations()
    props = [r["prompt"] for r in recs if r["operation"] == "propose"]
    lib_file = run_dir / "library.json"
    lib = SkillLibrary.load(lib_file) if lib_file.exists() else None
    return {
        "propose": len(props),
        "rule_lines": sum(p.count("- leaf_id=") for p in props),
        "history": sum(p.count("\nHistory ") for p in props),
        "targeted": sum(1 for r in evals if r.origin == "llm" and r.meta.get("intended_leaf")),
        "diagnose": sum(1 for r in recs if r["operation"] == "diagnose"),
        "merge": sum(1 for r in recs if r["operation"] == "merge"),
        "path_a": sum(1 for r in evals if r.meta.get("path") == "A"),
        "path_b": sum(1 for r in evals if r.meta.get("path") == "B"),
        "leaves": sum(len(sk.leaves) for sk in lib.skills.values()) if lib else 0,
        "skills": len(lib.skills) if lib else 0,
        "merges": sum(1 for a in lib.audit if a.get("event") == "merge") if lib else 0,
    }


def main() -> None:
    from autorobotist.experiment import ExperimentSpec, find_config, run_experiment

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=500)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--protocol", default="debug")
    ap.add_argument("--llm", default="offline")
    ap.add_argument("--out", default="/tmp/autorobotist-ablations")
    ap.add_argument("--results", default=str(HERE / "RESULTS.md"))
    args = ap.parse_args()

    raw = yaml.safe_load(find_config("ablations-pusher").read_text())
    raw.update(protocol=args.protocol, budgets=args.budget, seeds=list(args.seeds), name="ablations-pusher-bench")
    for v in raw["variants"]:
        if v.get("method") == "auto":
            v.setdefault("options", {})["llm"] = args.llm
    spec = ExperimentSpec.from_dict(raw)
    out = Path(args.out)
    if out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    outcome = run_experiment(spec, out, executor="inline", workers=1, log=None)
    wall = time.perf_counter() - t0
    assert outcome.table is not None
    from _results import machine_line, write_section

    cols = ["propose prompts", "L2 rule lines shown", "history entries shown", "children naming a rule",
            "Diagnose calls", "Merge calls", "Path A slots", "Path B slots", "leaves at end", "skills at end",
            "merges"]
    keys = ["propose", "rule_lines", "history", "targeted", "diagnose", "merge", "path_a", "path_b", "leaves",
            "skills", "merges"]
    lines = ["| variant | seed | " + " | ".join(cols) + " |", "|---|---:|" + "---:|" * len(cols)]
    for v in spec.variants:
        if v.method != "auto":
            continue
        for seed in spec.seeds:
            p = next(pl.path for pl in outcome.final if pl.variant.name == v.name and pl.seed == seed)
            vis = visibility(p)
            lines.append(f"| {v.label or v.name} | {seed} | " + " | ".join(str(vis[k]) for k in keys) + " |")
    body = "\n".join([
        machine_line(), "",
        f"Command: `studies/ablations.py --budget {args.budget} --seeds {' '.join(map(str, args.seeds))} "
        f"--protocol {args.protocol} --llm {args.llm}`: the shipped `ablations-pusher` config (Pusher-v0 5×5) with "
        f"protocol `{args.protocol}`, budget {args.budget} per run, backend `{args.llm}` for every auto variant; "
        f"{len(outcome.final)} runs in {wall:.0f} s wall."
        + (" The `debug` protocol's fitness is an instant pseudo-fitness from voxel counts, not robot performance, "
           "so the fitness column says nothing about the paper's ablation results; the point here is what each "
           "ablation changes." if args.protocol == "debug" else ""), "",
        "What each agent saw and did (from the run stores; rule lines and history entries counted in the propose "
        "prompts that were sent):", "", *lines, "",
        outcome.table.markdown().replace("### ", "#### "),
    ])
    print(body)
    write_section(Path(args.results), "## Ablations A1-A4 on Pusher (studies/ablations.py)", body)


if __name__ == "__main__":
    main()
