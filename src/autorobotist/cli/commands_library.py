"""``autorobotist library show|export runs/NAME``: the run's skill library on its own."""

from __future__ import annotations

import argparse
from pathlib import Path

from autorobotist.cli.common import CLIError, command, print_json, refuse_run_files


def _configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=("show", "export"), help="show: print it readably; export: write its JSON")
    p.add_argument("run", metavar="runs/NAME", help="an agent run folder")
    p.add_argument("--gen", type=int, default=None, help="the snapshot after this generation (default: latest)")
    p.add_argument("--json", action="store_true", help="show: print the library as JSON")
    p.add_argument("-o", "--output", default=None, help="export: file to write (default stdout)")


def library_path(run: str | Path, gen: int | None = None) -> Path:
    run = Path(run)
    if not (run / "run.sqlite").exists():
        raise CLIError(f"{run} is not a run folder (no run.sqlite)")
    path = run / "library.json" if gen is None else run / "library" / f"gen_{gen:04d}.json"
    if not path.exists():
        if gen is None:
            raise CLIError(f"{run} has no skill library (only Auto-Robotist runs have one)")
        snaps = sorted(p.stem for p in (run / "library").glob("gen_*.json"))
        raise CLIError(f"{run} has no library snapshot for generation {gen}; snapshots: {', '.join(snaps) or 'none'}")
    return path


@command("library", "Show or export a run's skill library (L1 archetypes, L2 rules, L3 evidence).", _configure)
def cmd_library(args: argparse.Namespace) -> int:
    from autorobotist.skills.library import SkillLibrary, json_text

    lib = SkillLibrary.load(library_path(args.run, args.gen))
    if args.action == "export":
        text = json_text(lib.to_dict()) + "\n"
        if args.output:
            refuse_run_files(args.output).write_text(text)
            print(f"wrote {args.output}")
        else:
            print(text, end="")
        return 0
    if args.json:
        print_json(lib.to_dict())
        return 0
    print(f"skill library of {args.run}: {len(lib.skills)} skills, {len(lib.unassigned)} unassigned observations")
    for s in sorted(lib.skills.values(), key=lambda s: -s.weight()):
        tag = " [imported]" if s.imported else ""
        print(f"\n{s.skill_id}{tag}  ({s.l1.structure}; weight {s.weight():.3f}; {len(s.observations)} obs; "
              f"tasks {', '.join(s.task_family)})")
        print(f"  L1: {s.l1.condition}")
        clash = {lf.leaf_id: [o.leaf_id for o in g if o is not lf] for g in s.contradictions() for lf in g}
        for lf in s.positive + s.negative:
            sign = "+" if lf.polarity == "positive" else "-"
            print(f"  {sign} {lf.leaf_id} {lf.claim}: g={lf.avg_gain:+.3f} support={lf.support}  {lf.description}")
            if lf.leaf_id in clash:
                print(f"    CONTRADICTION: {', '.join(clash[lf.leaf_id])} states the same claim with the opposite "
                      "polarity; both are shown with their evidence (ḡ, support) - neither is established")
            if lf.contested:
                print(f"    CONTESTED: a {lf.polarity} rule whose mean gain has the opposite sign over {lf.support} "
                      "observations; prompts list it apart, not as an established rule")
    across = lib.cross_skill_contradictions()
    if across:
        print(f"\nclaims held with both polarities by different skills: {len(across)}")
        for c in across:
            held = ", ".join(f"{r['skill_id']}/{r['leaf_id']} {r['polarity']} (g={r['avg_gain']:+.3f}, "
                             f"support {r['support']})" for r in c["rules"])
            print(f"  {c['claim']}: {held} - archetype-dependent, not a general rule")
    folded = [a for a in lib.audit if a.get("event") == "contradiction_resolved"]
    if folded:
        print(f"\ncontradictions resolved: {len(folded)}")
        for a in folded:
            print(f"  gen {a['gen']}: {a['skill_id']} {a['claim']}: {sorted(a['leaf_id_map'])} -> {a['survivor']} "
                  f"({a['polarity']}, g={a['avg_gain']:+.3f}, support {a['support']})")
    merges = [a for a in lib.audit if a.get("event") == "merge"]
    if merges:
        print(f"\nmerges: {len(merges)}")
        for m in merges:
            print(f"  gen {m['gen']}: {m['absorbed']} -> {m['survivor']} ({m.get('reason', '')})")
    return 0
