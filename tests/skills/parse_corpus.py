"""The parse corpus: answers in the shapes hosted models produce, with what each must parse to.

``parse_corpus.jsonl`` (next to this file) holds one answer per line::

    {"id", "shape", "op", "kind", "text", "args", "expect"}

``shape`` is the answer's style (well-formed, chatty, fenced, truncated, wrong-keys, wrong-shape,
mixed); ``kind`` is ``accept`` (the meaning is clear: the parser must deliver it) or ``refuse``
(accepting would corrupt the library: the parser must refuse it, wholly or the named item);
``args`` are the parse function's arguments besides the text; ``expect`` what the result must be:

- propose / propose_init: ``slots`` — per slot the body (list of rows) or null (refused / missing);
  optional ``skills`` / ``leaves`` — per slot the expected ``based_on_skill`` / ``intended_leaf_id``;
- attribute: ``skills`` — per design the skill id or null;
- add: ``action`` ("add" / "no_add") and, for an add, ``skill_id``;
- diagnose: ``decisions`` — obs id → "no_leaf", "new_leaf:<polarity>", "match:<leaf_id>" or null
  (no accepted decision);
- merge: ``clusters`` — list of skill-id lists;
- any op: ``parse_error: true`` — the whole answer is unusable.

:func:`check` runs one entry through the public ``parse_*`` functions (their signatures are those
of the package before and after the normalisation work, so ``studies/agent_fidelity.py`` can measure
both).  The test ``tests/skills/test_parse_corpus.py`` requires every entry to pass.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

CORPUS = Path(__file__).with_name("parse_corpus.jsonl")


def load_corpus(path: Path = CORPUS) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _run(entry: dict[str, Any]) -> Any:
    from autorobotist.skills import parse as P

    a = entry["args"]
    op, text = entry["op"], entry["text"]
    if op == "propose":
        known = {k: set(v) for k, v in a["known"].items()}
        slot_skills = {int(k): v for k, v in a.get("slot_skills", {}).items()}
        return P.parse_propose(text, a["n_slots"], a["grid"], known, slot_skills)
    if op == "propose_init":
        return P.parse_propose_init(text, a["n_designs"], a["grid"])
    if op == "attribute":
        return P.parse_attribute(text, a["n_designs"], a["known"])
    if op == "add":
        return P.parse_add(text, a["existing"], {int(k): g for k, g in a["candidates"].items()}, task=a["task"])
    if op == "diagnose":
        gains = {int(k): g for k, g in a.get("gains", {}).items()}
        return P.parse_diagnose(text, a["obs_ids"], a["leaf_ids"], a.get("context_obs_ids", []), gains)
    if op == "merge":
        return P.parse_merge(text, a["known"])
    raise ValueError(f"unknown op {op!r}")


def _decision(res: Any, oid: int) -> str | None:
    for x in res.assignments:
        if x.obs_id == oid:
            if x.decision == "match_existing":
                return f"match:{x.leaf_id}"
            if x.decision == "new_leaf":
                return f"new_leaf:{x.polarity}"
            return x.decision
    return None


def check(entry: dict[str, Any]) -> tuple[bool, str]:
    """(passed, what differed) for one corpus entry."""
    from autorobotist.skills.parse import ParseError

    exp = entry["expect"]
    try:
        res = _run(entry)
    except ParseError as exc:
        return bool(exp.get("parse_error")), f"ParseError: {exc}"
    if exp.get("parse_error"):
        return False, "parsed, but the answer should have been refused as a whole"
    op = entry["op"]
    if op in ("propose", "propose_init"):
        got = [s.design.body.to_list() if s.design is not None else None for s in res.slots]
        if got != exp["slots"]:
            return False, f"slots {got} != {exp['slots']} ({res.rejected})"
        if "skills" in exp:
            skills = [s.design.based_on_skill if s.design is not None else None for s in res.slots]
            if skills != exp["skills"]:
                return False, f"skills {skills} != {exp['skills']}"
        if "leaves" in exp:
            leaves = [s.design.intended_leaf_id if s.design is not None else None for s in res.slots]
            if leaves != exp["leaves"]:
                return False, f"leaves {leaves} != {exp['leaves']}"
        return True, ""
    if op == "attribute":
        got = [res.skill_for(i) for i in range(entry["args"]["n_designs"])]
        return got == exp["skills"], f"skills {got} != {exp['skills']} ({res.rejected})"
    if op == "add":
        sid = res.skill.skill_id if res.skill is not None else None
        ok = res.action == exp["action"] and (exp["action"] != "add" or sid == exp.get("skill_id"))
        return ok, f"action {res.action} {sid} != {exp['action']} {exp.get('skill_id')} ({res.rejected})"
    if op == "diagnose":
        got = {k: _decision(res, int(k)) for k in exp["decisions"]}
        return got == exp["decisions"], f"decisions {got} != {exp['decisions']} ({res.rejected})"
    if op == "merge":
        got = [c.skill_ids for c in res.clusters]
        return got == exp["clusters"], f"clusters {got} != {exp['clusters']} ({res.rejected})"
    return False, f"unknown op {op!r}"


def rates(entries: list[dict[str, Any]]) -> dict[str, Any]:
    """Share of ``accept`` entries parsed correctly and of ``refuse`` entries correctly refused."""
    out: dict[str, Any] = {"n": len(entries)}
    for kind in ("accept", "refuse"):
        sel = [e for e in entries if e["kind"] == kind]
        passed = sum(1 for e in sel if check(e)[0])
        out[kind] = {"n": len(sel), "passed": passed, "share": passed / len(sel) if sel else None}
    shapes: dict[str, list[int]] = {}
    for e in entries:
        s = shapes.setdefault(e["shape"], [0, 0])
        s[0] += 1
        s[1] += int(check(e)[0])
    out["by_shape"] = {k: {"n": v[0], "passed": v[1]} for k, v in sorted(shapes.items())}
    return out
