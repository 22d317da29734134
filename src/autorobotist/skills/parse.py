"""Parsers and validators for LLM answers (the schemas of docs/llm-operations.md).

Every answer, from a language model or from the offline heuristic backend, goes through these
functions.  :func:`extract_json` finds the JSON object in the raw text; one ``parse_*`` function per
operation turns it into small dataclasses.  A single bad item (one design, one assignment, one
leaf) never raises: it is dropped and the reason is recorded in the result's ``rejected`` list.
:class:`ParseError` is raised only when the whole document is unusable (no JSON object, or the
top-level key of the schema is missing or of the wrong type).

What a hosted model writes is normalised when its meaning is clear (each fix leaves a note):
JSON in fences or prose, Python-literal dicts, a top-level list instead of the object, a truncated
answer (its complete items are kept), the schema's keys under common synonyms or one wrapper object
deeper; bodies as nested lists, lists of row strings, digit grids in text or fences, numeric strings,
a flat list of n² values or one extra level of nesting; skill and leaf ids in CamelCase, with
hyphens or spaces; an unknown ``based_on_skill`` (the body is kept, the child is attributed like
any other); an L1 condition outside 10–25 words (kept with a warning).  What would corrupt the
library is still refused: wrong body shapes and infeasible bodies that cannot be repaired, unknown
skill or leaf ids where evidence would attach to them, rule text with coordinates, row/column
indices or body templates, a skill born with L2/L3 content, a skill id that stays invalid after
normalisation (more than 3 words, version suffix), a leaf whose polarity contradicts its gain
(docs/agent.md lists them).
"""

from __future__ import annotations

import ast
import json
import re
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from autorobotist.design.body import Body, BodyFormatError
from autorobotist.design.validity import WRONG_SHAPE, check, repair
from autorobotist.skills.rules import (
    claim_violations,
    condition_length_warning,
    condition_violations,
    group_label_violations,
    normalise_name,
    rule_text_violations,
    skill_id_violations,
    structure_violations,
)

_NULL_STRINGS = {"", "null", "none", "nil", "n/a"}
POLARITIES = ("positive", "negative")
DIAGNOSE_DECISIONS = ("match_existing", "new_leaf", "no_leaf")
UPDATE_MODES = ("overwrite", "append")


class ParseError(ValueError):
    """The LLM answer as a whole cannot be used (no JSON object, or the schema's top level is wrong)."""


# ----- JSON extraction ------------------------------------------------------------------------
_FENCE = re.compile(r"```[ \t]*(?:json|JSON|javascript|js)?[ \t]*\r?\n?(.*?)```", re.DOTALL)
_TRAILING_COMMA = re.compile(r",(\s*[}\]])")


def _loads_any(text: str) -> Any:
    """``json.loads`` tolerating trailing commas, then a Python literal (``'single quotes'``, ``None``,
    ``True``) read with :func:`ast.literal_eval`; raises ValueError when neither works."""
    for candidate in (text, _TRAILING_COMMA.sub(r"\1", text)):
        try:
            return json.loads(candidate)
        except (json.JSONDecodeError, RecursionError):
            continue
    if len(text) <= 200_000:
        try:
            return ast.literal_eval(text)
        except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
            pass
    raise ValueError("not JSON")


def _loads_object(text: str) -> dict[str, Any] | None:
    """:func:`_loads_any` restricted to objects; None unless the result is a JSON object."""
    try:
        obj = _loads_any(text)
    except ValueError:
        return None
    return obj if isinstance(obj, dict) else None


def _loads_list(text: str) -> list[Any] | None:
    try:
        obj = _loads_any(text)
    except ValueError:
        return None
    return obj if isinstance(obj, list) else None


def _balanced_objects(text: str) -> list[str]:
    """Every top-level balanced ``{...}`` span of ``text``, in order (string literals respected)."""
    spans: list[str] = []
    depth = 0
    start = -1
    in_str = False
    escape = False
    for i, ch in enumerate(text):
        if in_str:
            if escape:
                escape = False
            elif ch == "\\":
                escape = True
            elif ch == '"':
                in_str = False
            continue
        if ch == '"' and depth > 0:
            in_str = True
        elif ch == "{":
            if depth == 0:
                start = i
            depth += 1
        elif ch == "}" and depth > 0:
            depth -= 1
            if depth == 0:
                spans.append(text[start : i + 1])
    return spans


def extract_json(text: str | None) -> dict[str, Any]:
    """The JSON object in an LLM answer.

    Accepts plain JSON, JSON inside ```json fences, and JSON surrounded by prose (the first
    balanced top-level ``{...}`` that parses wins).  Trailing commas are tolerated.  Raises
    :class:`ParseError` for empty responses and when no JSON object can be found.
    """
    if text is None or not str(text).strip():
        raise ParseError("empty response: expected a JSON object")
    text = str(text).strip()
    obj = _loads_object(text)
    if obj is not None:
        return obj
    for block in _FENCE.findall(text):
        obj = _loads_object(block.strip())
        if obj is not None:
            return obj
    for span in _balanced_objects(text):
        obj = _loads_object(span)
        if obj is not None:
            return obj
    head = text[:80].replace("\n", " ")
    raise ParseError(f"no JSON object found in the response ({len(text)} chars, starting {head!r})")


#: Synonyms hosted models use for the schema's list keys and item keys (first: the schema's own).
KEY_SYNONYMS: dict[str, tuple[str, ...]] = {
    "designs": ("designs", "mutations", "children", "proposals", "candidates", "robots", "bodies", "variations"),
    "assignments": ("assignments", "attributions", "classifications", "results", "labels"),
    "leaf_assignments": ("leaf_assignments", "assignments", "decisions", "leaf_decisions"),
    "clusters": ("clusters", "merges", "groups", "merge_clusters"),
    "body": ("body", "grid", "matrix", "body_grid", "voxels", "robot", "design", "child_body"),
    "slot_index": ("slot_index", "slot", "slot_id", "index"),
    "based_on_skill": ("based_on_skill", "skill_id", "skill"),
    "intended_leaf_id": ("intended_leaf_id", "leaf_id", "intended_leaf", "leaf"),
    "local_index": ("local_index", "design_index", "index", "id"),
}


def _get(item: Mapping[str, Any], key: str, notes: list[str] | None = None, where: str = "") -> Any:
    """``item[key]`` or the value of its first synonym present (with a note naming the synonym)."""
    for k in KEY_SYNONYMS.get(key, (key,)):
        if k in item:
            if k != key and notes is not None:
                notes.append(f"{where}: key {k!r} read as {key!r}")
            return item[k]
    return None


def _has(item: Mapping[str, Any], key: str) -> bool:
    return any(k in item for k in KEY_SYNONYMS.get(key, (key,)))


def _salvage_truncated(text: str, key: str) -> list[Any] | None:
    """The complete items of an answer cut off inside its ``key`` list (None: nothing to salvage)."""
    for k in KEY_SYNONYMS.get(key, (key,)):
        m = re.search(rf'"{re.escape(k)}"\s*:\s*\[', text)
        if m is None:
            continue
        items = [o for span in _balanced_objects(text[m.end():]) if (o := _loads_object(span)) is not None]
        if items:
            return items
    return None


def extract_doc(text: str | None, key: str, op: str) -> tuple[dict[str, Any], list[str]]:
    """The answer's JSON object, normalised so that ``key`` (a list key of the schema) can be read.

    On top of :func:`extract_json`: a top-level list is taken as the ``key`` list; an object whose
    one wrapper value holds the key is unwrapped; a truncated answer keeps its complete items.
    Returns ``(doc, notes)``.
    """
    notes: list[str] = []
    if text is not None and str(text).strip():
        raw = str(text).strip()
        fenced = [b.strip() for b in _FENCE.findall(raw)]
        for candidate in [raw, *fenced]:
            if candidate.startswith("["):
                lst = _loads_list(candidate)
                if lst is not None:
                    notes.append(f"{op}: the answer is a bare list; read as {key!r}")
                    return {key: lst}, notes
    try:
        doc = extract_json(text)
    except ParseError:
        items = _salvage_truncated(str(text or ""), key)
        if items is None:
            raise
        notes.append(f"{op}: the answer is cut off (truncated JSON); kept its {len(items)} complete item(s)")
        return {key: items}, notes
    if not _has(doc, key):
        wrapped = [v for v in doc.values() if isinstance(v, dict) and _has(v, key)]
        if len(wrapped) == 1:
            notes.append(f"{op}: {key!r} found one level down, inside a wrapper object")
            doc = wrapped[0]
    later = _last_object_with(str(text or ""), key)
    if later is not None and later != doc:
        notes.append(f"{op}: several JSON objects hold {key!r}; read the last one as the answer (an earlier one "
                     "echoed the schema example)")
        doc = later
    return doc, notes


def _last_object_with(text: str, key: str) -> dict[str, Any] | None:
    """The last JSON object of ``text`` (fenced or a top-level span) that holds ``key``, when there are at least
    two such objects; else None.  A model that echoes the prompt's schema example before its answer writes
    the answer last."""
    raw = text.strip()
    if _loads_object(raw) is not None:
        return None  # the whole answer is one JSON document
    found = [o for b in _FENCE.findall(raw) if (o := _loads_object(b.strip())) is not None and _has(o, key)]
    if len(found) < 2:
        found = [o for span in _balanced_objects(raw) if (o := _loads_object(span)) is not None and _has(o, key)]
    return found[-1] if len(found) >= 2 else None


def _top_list(doc: dict[str, Any], key: str, op: str, notes: list[str] | None = None) -> list[Any]:
    if not _has(doc, key):
        raise ParseError(f"{op} answer has no {key!r} key (keys: {sorted(doc)})")
    value = _get(doc, key, notes, op)
    if value is None:
        return []
    if not isinstance(value, list):
        raise ParseError(f"{op} answer: {key!r} must be a list, got {type(value).__name__}")
    return value


# ----- small coercions ------------------------------------------------------------------------
def _as_int(value: Any) -> int | None:
    """An int from an int, an integral float or a numeric string; None otherwise (bools excluded)."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return value
    if isinstance(value, float) and value.is_integer():
        return int(value)
    if isinstance(value, str) and re.fullmatch(r"\s*-?\d{1,4000}\s*", value):  # int() stops at 4,300 digits
        return int(value)
    return None


def _as_opt_str(value: Any) -> str | None:
    """A stripped string, or None for null/"null"/"none"/empty."""
    if value is None:
        return None
    s = str(value).strip()
    return None if s.lower() in _NULL_STRINGS else s


def match_id(name: str | None, known: Collection[str]) -> tuple[str | None, str]:
    """``name`` resolved against ``known`` ids: exact, else by snake_case normalisation
    ("RigidFrame", "rigid-frame", "Rigid Frame" → "rigid_frame", "pos-0"/"POS0" → "pos_0").
    Returns ``(id or None, note)``; the note is "" for an exact match."""
    if name is None:
        return None, ""
    if name in known:
        return name, ""
    norm = normalise_name(name)
    candidates = {normalise_name(k): k for k in known}
    hit = candidates.get(norm) or candidates.get(re.sub(r"^(pos|neg)_?(\d+)$", r"\1_\2", norm))
    if hit is not None:
        return hit, f"id {name!r} read as {hit!r}"
    return None, ""


def _as_text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, str):
        return value.strip()
    return json.dumps(value, sort_keys=True)


_ROW_BRACKETS = re.compile(r"[\[\]()]")
_ROW_SEPARATED = re.compile(r"^\s*-?\d+(?:\s*[,;| \t]\s*-?\d+)+\s*$")
_ROW_DIGITS = re.compile(r"^\s*\d{2,}\s*$")


def _row_ints(text: str) -> list[int] | None:
    """One body row from text: "0 1 3", "0,1,3", "[0, 1, 3]," or "013"; None if it is not a row."""
    t = _ROW_BRACKETS.sub(" ", text).strip().rstrip(",").strip()
    if _ROW_SEPARATED.match(t):
        nums = re.findall(r"-?\d+", t)
        return [int(x) for x in nums] if all(len(x) <= 4000 for x in nums) else None
    if _ROW_DIGITS.match(t):
        return [int(ch) for ch in t.strip()]
    return None


def _int_cell(v: Any) -> int | None:
    if isinstance(v, bool):
        return None
    if isinstance(v, int):
        return v
    if isinstance(v, float) and v.is_integer():
        return int(v)
    if isinstance(v, str) and re.fullmatch(r"\s*-?\d{1,4000}(?:\.0+)?\s*", v):
        return int(v.strip().split(".")[0])  # not via float: "1000...0.0" would be inf
    return None


def _grid_rows(value: Any, n: int, notes: list[str], depth: int = 0) -> list[list[int]] | str:
    """``value`` as rows of ints, or the reason it is not a body (shape is checked by the caller)."""
    if depth > 3:
        return "body is nested too deeply"
    if isinstance(value, dict):
        inner = _get(value, "body")
        if inner is None and "rows" in value:
            inner = value["rows"]
        if inner is None:
            return f"body is an object without a grid (keys {sorted(value)})"
        notes.append("body given as an object; read its grid")
        return _grid_rows(inner, n, notes, depth + 1)
    if isinstance(value, str):
        text = value.strip()
        blocks = _FENCE.findall(text)
        if blocks:
            text = blocks[0].strip()
        if text.startswith("["):
            lst = _loads_list(text)
            if lst is not None:
                notes.append("body given as JSON text; parsed")
                return _grid_rows(lst, n, notes, depth + 1)
        rows = [r for ln in text.splitlines() if (r := _row_ints(ln)) is not None]
        if rows:
            notes.append("body given as a text grid of digits; read row by row")
            return rows
        try:
            return Body.from_text(text).to_list()
        except BodyFormatError as exc:
            return f"body text could not be read: {exc}"
    if not isinstance(value, list) or not value:
        return f"body is not a list of lists of integers (got {type(value).__name__})"
    if len(value) == 1 and isinstance(value[0], list) and value[0] and all(isinstance(r, list) for r in value[0]):
        notes.append("body wrapped in one extra list; unwrapped")
        return _grid_rows(value[0], n, notes, depth + 1)
    if all(isinstance(r, str) for r in value):
        rows = [_row_ints(r) for r in value]
        if any(r is None for r in rows):
            return "body rows are strings that are not rows of digits"
        notes.append("body given as a list of row strings; read as digits")
        return [r for r in rows if r is not None]
    if all(isinstance(r, list) for r in value):
        out: list[list[int]] = []
        coerced = False
        for r in value:
            row = []
            for v in r:
                iv = _int_cell(v)
                if iv is None:
                    return f"body entries must be integers, got {repr(v)[:60]}"
                coerced |= not isinstance(v, int) or isinstance(v, bool)
                row.append(iv)
            out.append(row)
        if coerced:
            notes.append("body entries given as strings or floats; read as integers")
        return out
    cells = [_int_cell(v) for v in value]
    if len(value) == n * n and all(c is not None for c in cells):
        notes.append(f"body given as a flat list of {n * n} values; read row by row")
        return [[int(c) for c in cells[i * n:(i + 1) * n]] for i in range(n)]  # type: ignore[arg-type]
    return f"body is not a list of lists of integers (got a list of {type(value[0]).__name__})"


def parse_body(value: Any, grid_size: int, notes: list[str] | None = None) -> tuple[Body | None, str]:
    """A ``grid_size``×``grid_size`` :class:`Body` from what a model wrote; else a reason.

    Accepted: a list of lists of integers (numeric strings and integral floats too), a list of row
    strings ("01330" or "0 1 3 3 0"), a digit grid or JSON in a string (fenced or with prose around
    it), glyph text, a flat list of n² values, one extra level of list nesting, an object holding the
    grid.  Each normalisation is appended to ``notes``.  Values are not checked here (FIXED or
    out-of-range voxels are :func:`vet_body`'s business); only the container shape and integer
    entries are.
    """
    local: list[str] = []
    rows = _grid_rows(value, grid_size, local)
    if isinstance(rows, str):
        return None, rows
    try:
        body = Body.from_list(rows)
    except BodyFormatError as exc:
        return None, f"bad body: {exc}"
    if body.shape != (grid_size, grid_size):
        return None, f"wrong shape {body.shape[0]}x{body.shape[1]}, expected {grid_size}x{grid_size}"
    if notes is not None:
        notes.extend(local)
    return body, ""


# ----- body vetting ---------------------------------------------------------------------------
def vet_body(
    body: Body,
    grid_size: int,
    seen_hashes: Collection[str] = (),
    parent_hash: str | None = None,
) -> tuple[Body | None, str, list[str]]:
    """Check a proposed body before evaluation: ``(body or None, reason, repair_actions)``.

    Applies :func:`~autorobotist.design.validity.check`; an infeasible body is passed through
    :func:`~autorobotist.design.validity.repair`, which fixes only local, unambiguous problems.  A
    body identical to the parent (``parent_hash``) or whose :attr:`Body.hash` is in ``seen_hashes``
    (already evaluated or proposed) is rejected.  ``seen_hashes`` is not modified.  ``reason`` is ""
    on success.
    """
    actions: list[str] = []
    violations = check(body, grid_size)
    if violations:
        if any(v.code == WRONG_SHAPE for v in violations):
            return None, "; ".join(str(v) for v in violations), actions
        fixed = repair(body, grid_size)
        actions = list(fixed.actions)
        if fixed.body is None:
            listed = "; ".join(str(v) for v in violations)
            return None, f"invalid body ({listed}) and not repairable: {fixed.reason}", actions
        body = fixed.body
    if parent_hash is not None and body.hash == parent_hash:
        return None, "identical to the parent body", actions
    if body.hash in seen_hashes:
        return None, f"duplicate of an already proposed or evaluated body ({body.hash})", actions
    return body, "", actions


# ----- propose / propose_init -----------------------------------------------------------------
@dataclass
class ProposedDesign:
    """One usable design from a propose / propose_init answer."""

    slot_index: int
    body: Body
    reasoning: str = ""
    based_on_skill: str | None = None
    intended_leaf_id: str | None = None
    notes: list[str] = field(default_factory=list)
    """Non-fatal fixes applied while parsing or vetting (e.g. an unknown leaf id set to None)."""
    refused_credit: dict[str, str] | None = None
    """What the answer named but was not credited (``{"skill": id}`` and/or ``{"leaf": id}``: a skill other
    than the slot's, a leaf the prompt did not show); None when the credit stands as named."""


@dataclass
class SlotResult:
    """The outcome for one slot: a design, or the reason there is none."""

    slot_index: int
    design: ProposedDesign | None = None
    reason: str = ""


@dataclass
class ProposeResult:
    """A parsed propose answer: one :class:`SlotResult` per slot, in slot order."""

    slots: list[SlotResult]
    rejected: list[str] = field(default_factory=list)
    """Every rejection reason, slot-level and item-level (items that map to no slot included)."""
    notes: list[str] = field(default_factory=list)

    @property
    def designs(self) -> list[ProposedDesign]:
        return [s.design for s in self.slots if s.design is not None]

    @property
    def failed_slots(self) -> list[int]:
        return [s.slot_index for s in self.slots if s.design is None]


def _assign_slots(
    items: list[Any], n_slots: int, op: str
) -> tuple[dict[int, tuple[int, dict[str, Any]]], list[str], list[str]]:
    """Map design items to slots: explicit ``slot_index`` first, then list position for items without."""
    taken: dict[int, tuple[int, dict[str, Any]]] = {}
    rejected: list[str] = []
    notes: list[str] = []
    positional: list[tuple[int, dict[str, Any]]] = []
    for pos, item in enumerate(items):
        if isinstance(item, list):
            item = {"body": item}
            notes.append(f"{op} item {pos}: a bare body; read as a design without slot_index")
        if not isinstance(item, dict):
            rejected.append(f"{op} item {pos}: not a JSON object ({type(item).__name__})")
            continue
        raw_slot = _get(item, "slot_index", notes, f"{op} item {pos}")
        if raw_slot is None:
            positional.append((pos, item))
            continue
        slot = _as_int(raw_slot)
        if slot is None or not 0 <= slot < n_slots:
            rejected.append(f"{op} item {pos}: slot_index {raw_slot!r} is not in 0..{n_slots - 1}")
        elif slot in taken:
            rejected.append(f"{op} item {pos}: duplicate slot_index {slot} (kept the first design for it)")
        else:
            taken[slot] = (pos, item)
    for pos, item in positional:
        if pos < n_slots and pos not in taken:
            taken[pos] = (pos, item)
            notes.append(f"{op} item {pos}: no slot_index, assigned to slot {pos} by position")
        else:
            rejected.append(f"{op} item {pos}: no slot_index and slot {pos} is not free")
    return taken, rejected, notes


def parse_propose(
    text: str,
    n_slots: int,
    grid_size: int,
    known_skill_leaves: Mapping[str, Collection[str]],
    slot_skills: Mapping[int, str | None] | None = None,
    shown_leaves: Mapping[int, Collection[str]] | None = None,
) -> ProposeResult:
    """Parse a ``propose`` answer into one result per slot ``0..n_slots-1``.

    A slot is rejected (with a reason) when its design is missing, duplicated, not a list of lists,
    of the wrong shape, or names a skill id not in ``known_skill_leaves``.  An ``intended_leaf_id``
    that is not a leaf of the named skill is set to None with a note; the body is kept.  When
    ``slot_skills`` (slot → assigned skill id) is given, a design without ``based_on_skill`` gets the
    slot's skill.  A ``based_on_skill``
    that names no skill (after id normalisation, :func:`match_id`) keeps the body: the design counts as
    untargeted (skill and leaf None, with a note) and is attributed like any other child.  Body
    validity and duplicates are checked separately by :func:`vet_body` / :func:`vet_proposals`.

    Credit goes only to what the prompt showed for the slot: with ``slot_skills``, a design
    naming another skill than its slot's (one of the library or not) is kept as an untargeted edit
    (skill and leaf None: no eq. 2 update), and with ``shown_leaves`` (slot → the leaf ids its prompt
    listed) an ``intended_leaf_id`` outside that set is dropped; each with a note saying why.
    """
    doc, doc_notes = extract_doc(text, "designs", "propose")
    items = _top_list(doc, "designs", "propose", doc_notes)
    taken, rejected, notes = _assign_slots(items, n_slots, "propose")
    notes = doc_notes + notes
    slots: list[SlotResult] = []
    for slot in range(n_slots):
        if slot not in taken:
            reason = f"slot {slot}: no design returned"
            rejected.append(reason)
            slots.append(SlotResult(slot, None, reason))
            continue
        _, item = taken[slot]
        d_notes: list[str] = []
        body, why = parse_body(_get(item, "body", d_notes, f"slot {slot}"), grid_size, d_notes)
        if body is None:
            reason = f"slot {slot}: {why}"
            rejected.append(reason)
            slots.append(SlotResult(slot, None, reason))
            continue
        named = _as_opt_str(_get(item, "based_on_skill"))
        skill = named
        assigned = slot_skills.get(slot) if slot_skills is not None else None
        if skill is None and assigned is not None:
            skill = assigned
            d_notes.append(f"slot {slot}: based_on_skill missing, set to the assigned skill {assigned!r}")
        if skill is not None and skill not in known_skill_leaves:
            hit, how = match_id(skill, known_skill_leaves)
            if hit is not None:
                d_notes.append(f"slot {slot}: skill {how}")
                skill = hit
            else:
                d_notes.append(f"slot {slot}: based_on_skill {named!r} names no skill; the body is kept as an "
                               "untargeted edit (attributed like any other child)")
                skill = None
        refused: dict[str, str] = {}
        leaf = _as_opt_str(_get(item, "intended_leaf_id"))
        if slot_skills is not None and skill is not None and skill != assigned:
            shown = f"the slot's skill {assigned!r}" if assigned is not None else "no skill for this slot"
            d_notes.append(f"slot {slot}: credit refused: the design names skill {skill!r} but the prompt showed "
                           f"{shown}; kept as an untargeted edit (no rule is credited)")
            refused["skill"] = skill
            if leaf is not None:
                refused["leaf"] = leaf
            skill = None
        if leaf is not None and skill is None:
            d_notes.append(f"slot {slot}: intended_leaf_id {leaf!r} without a known skill; set to None")
            leaf = None
        if leaf is not None:
            leaves = known_skill_leaves.get(skill, ()) if skill is not None else ()
            if shown_leaves is not None:
                leaves = set(leaves) & set(shown_leaves.get(slot, ()))
            if leaf not in leaves:
                hit, how = match_id(leaf, leaves)
                if hit is not None:
                    d_notes.append(f"slot {slot}: leaf {how}")
                    leaf = hit
            if leaf not in leaves:
                where = "shown for skill" if shown_leaves is not None else "a leaf of skill"
                d_notes.append(f"slot {slot}: credit refused: intended_leaf_id {leaf!r} is not {where} {skill!r}; "
                               "set to None")
                refused["leaf"] = leaf
                leaf = None
        design = ProposedDesign(slot, body, _as_text(item.get("reasoning")), skill, leaf, d_notes,
                                refused or None)
        notes.extend(d_notes)
        slots.append(SlotResult(slot, design, ""))
    return ProposeResult(slots, rejected, notes)


def parse_propose_init(text: str, n_designs: int, grid_size: int) -> ProposeResult:
    """Parse a ``propose_init`` answer: designs are numbered by position (``slot_index`` 0..n-1).

    Extra designs beyond ``n_designs`` are rejected; bad bodies are rejected with a reason; a short
    answer leaves the remaining slots empty with "no design returned".
    """
    doc, notes = extract_doc(text, "designs", "propose_init")
    items = _top_list(doc, "designs", "propose_init", notes)
    rejected: list[str] = []
    slots: list[SlotResult] = []
    usable: list[dict[str, Any]] = []
    for pos, item in enumerate(items):
        if isinstance(item, list):
            item = {"body": item}
        if not isinstance(item, dict):
            rejected.append(f"propose_init item {pos}: not a JSON object ({type(item).__name__})")
        else:
            usable.append(item)
    for pos, item in enumerate(usable):
        if pos >= n_designs:
            rejected.append(f"propose_init item {pos}: more designs than the {n_designs} requested")
            continue
        d_notes: list[str] = []
        body, why = parse_body(_get(item, "body", d_notes, f"design {pos}"), grid_size, d_notes)
        if body is None:
            reason = f"design {pos}: {why}"
            rejected.append(reason)
            slots.append(SlotResult(pos, None, reason))
        else:
            notes.extend(d_notes)
            slots.append(SlotResult(pos, ProposedDesign(pos, body, _as_text(item.get("reasoning")), notes=d_notes)))
    for pos in range(len(slots), n_designs):
        reason = f"design {pos}: no design returned"
        rejected.append(reason)
        slots.append(SlotResult(pos, None, reason))
    return ProposeResult(slots, rejected, notes)


def vet_proposals(
    result: ProposeResult,
    grid_size: int,
    seen_hashes: Collection[str] = (),
    parent_hash: str | None = None,
) -> ProposeResult:
    """Apply :func:`vet_body` to every design of ``result`` in slot order (a new result is returned).

    Designs that repeat an earlier design of the same batch are rejected too; repaired bodies
    replace the originals and their repair actions are added to the design's notes.
    """
    seen = set(seen_hashes)
    rejected = list(result.rejected)
    notes = list(result.notes)
    slots: list[SlotResult] = []
    for s in result.slots:
        if s.design is None:
            slots.append(s)
            continue
        body, reason, actions = vet_body(s.design.body, grid_size, seen, parent_hash)
        if body is None:
            msg = f"slot {s.slot_index}: {reason}"
            rejected.append(msg)
            slots.append(SlotResult(s.slot_index, None, msg))
            continue
        seen.add(body.hash)
        d_notes = list(s.design.notes) + [f"slot {s.slot_index}: repair: {a}" for a in actions]
        notes.extend(f"slot {s.slot_index}: repair: {a}" for a in actions)
        slots.append(SlotResult(s.slot_index, replace(s.design, body=body, notes=d_notes)))
    return ProposeResult(slots, rejected, notes)


# ----- attribute ------------------------------------------------------------------------------
@dataclass
class Assignment:
    """One attribution: design ``local_index`` → ``skill_id`` (None: the unassigned pool)."""

    local_index: int
    skill_id: str | None
    reason: str = ""


@dataclass
class AttributeResult:
    assignments: dict[int, Assignment]
    rejected: list[str] = field(default_factory=list)
    missing: list[int] = field(default_factory=list)
    """Designs with no usable answer (they go to the unassigned pool)."""
    notes: list[str] = field(default_factory=list)
    """Normalisations applied (synonym keys, ids read in snake_case)."""

    def skill_for(self, local_index: int) -> str | None:
        a = self.assignments.get(local_index)
        return a.skill_id if a is not None else None


def parse_attribute(text: str, n_designs: int, known_skill_ids: Collection[str]) -> AttributeResult:
    """Parse an ``attribute`` answer for designs ``0..n_designs-1``.

    An item with an out-of-range or duplicate ``local_index`` or an unknown skill id is rejected
    with a reason; designs without an accepted item are listed in ``missing`` and count as null.
    """
    doc, notes = extract_doc(text, "assignments", "attribute")
    items = _top_list(doc, "assignments", "attribute", notes)
    known = set(known_skill_ids)
    out: dict[int, Assignment] = {}
    rejected: list[str] = []
    for pos, item in enumerate(items):
        if not isinstance(item, dict):
            rejected.append(f"attribute item {pos}: not a JSON object")
            continue
        raw_idx = _get(item, "local_index", notes, f"attribute item {pos}")
        idx = _as_int(raw_idx)
        if idx is None or not 0 <= idx < n_designs:
            rejected.append(f"attribute item {pos}: local_index {raw_idx!r} not in 0..{n_designs - 1}")
            continue
        if idx in out:
            rejected.append(f"attribute item {pos}: duplicate local_index {idx} (kept the first)")
            continue
        sid = _as_opt_str(item["skill_id"] if "skill_id" in item else item.get("skill"))
        if sid is not None and sid not in known:
            hit, how = match_id(sid, known)
            if hit is None:
                rejected.append(f"attribute item {pos}: unknown skill id {sid!r} for design {idx}")
                continue
            notes.append(f"attribute item {pos}: skill {how}")
            sid = hit
        out[idx] = Assignment(idx, sid, _as_text(item.get("reason")))
    missing = [i for i in range(n_designs) if i not in out]
    return AttributeResult(out, rejected, missing, notes)


# ----- add ------------------------------------------------------------------------------------
@dataclass
class NewSkill:
    """The L1 identity proposed by an ``add`` answer (L2/L3 are empty at birth)."""

    skill_id: str
    task_family: list[str]
    structure: str
    condition: str


@dataclass
class AddDecision:
    """A parsed ``add`` answer.

    ``action`` is the accepted action: "add" only when the new skill passed every check, else
    "no_add".  ``requested_action`` is what the answer asked for; ``rejected`` lists why an
    add was refused (and any dropped inspired_obs_ids).
    """

    action: str
    skill: NewSkill | None
    inspired_obs_ids: list[int]
    reasoning: dict[str, Any]
    requested_action: str
    rejected: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def accepted(self) -> bool:
        return self.action == "add"


def _is_empty_container(value: Any) -> bool:
    return value is None or value == [] or value == {}


def parse_add(
    text: str,
    existing_ids: Collection[str],
    candidate_obs_ids: Collection[int] | Mapping[int, float | None],
    task: str | None = None,
) -> AddDecision:
    """Parse an ``add`` answer and enforce the Add rules.

    An add is refused (``action`` becomes "no_add", reasons in ``rejected``) when the skill_id is not
    snake_case of at most 3 words, has a version suffix, or already exists; when the L1 condition is
    not 10-25 words or names coordinates; when the structure is not one word; when L2/L3 are not
    empty; when ``duplicate_risk`` is "high"; or when no inspired observation is a candidate.
    ``candidate_obs_ids`` are the observation ids shown as candidates; given as a mapping
    obs_id → gain, ids whose gain is not > 0 are not candidates.  With ``task`` given, the new
    skill's task family is ``[task]`` whatever the answer says (with a note when it differs).
    """
    doc = extract_json(text)
    decision = doc.get("decision", doc if "action" in doc else None)
    if decision is None:
        wrapped = [v for v in doc.values() if isinstance(v, dict) and isinstance(v.get("decision"), dict)]
        decision = wrapped[0]["decision"] if len(wrapped) == 1 else None
    if not isinstance(decision, dict):
        raise ParseError(f"add answer has no 'decision' object (keys: {sorted(doc)})")
    requested = normalise_name(_as_text(decision.get("action")))
    if requested in ("noadd", "no", "none", "skip"):
        requested = "no_add"
    reasoning = decision.get("reasoning")
    reasoning = reasoning if isinstance(reasoning, dict) else {"text": _as_text(reasoning)}
    rejected: list[str] = []
    notes: list[str] = []

    def refuse(reason: str) -> AddDecision:
        return AddDecision("no_add", None, [], reasoning, requested, [*rejected, reason], notes)

    if requested not in ("add", "no_add"):
        return refuse(f"action {decision.get('action')!r} is neither 'add' nor 'no_add'")
    if requested == "no_add":
        if not _is_empty_container(decision.get("skill")):
            notes.append("no_add answer carried a skill; ignored")
        return AddDecision("no_add", None, [], reasoning, requested, rejected, notes)

    raw = decision.get("skill")
    if not isinstance(raw, dict):
        return refuse("action is 'add' but 'skill' is not an object")
    sid = _as_text(raw.get("skill_id"))
    norm = normalise_name(sid) if sid else sid
    if norm != sid and skill_id_violations(sid) and not skill_id_violations(norm):
        notes.append(f"skill_id {sid!r} normalised to {norm!r}")
        sid = norm
    problems = skill_id_violations(sid)
    if not problems and sid in existing_ids:
        problems.append(f"skill_id {sid!r} already exists")
    l1 = raw.get("l1") if isinstance(raw.get("l1"), dict) else {}
    condition = _as_text(l1.get("condition")) or _as_text(raw.get("condition"))
    top_condition = _as_text(raw.get("condition"))
    if top_condition and _as_text(l1.get("condition")) and top_condition != _as_text(l1.get("condition")):
        notes.append("skill.condition differs from l1.condition; used l1.condition")
    problems += condition_violations(condition, length=False)
    warning = condition_length_warning(condition) if condition else ""
    if warning:
        notes.append(f"warning: {warning}; accepted")
    structure = _as_text(l1.get("structure")).strip().lower()
    if structure_violations(structure) and structure:
        joined = "-".join(w for w in re.split(r"[^a-z0-9]+", structure) if w)
        if joined and not structure_violations(joined) and len(joined.split("-")) <= 2:
            notes.append(f"structure {structure!r} read as {joined!r}")
            structure = joined
    problems += structure_violations(structure)
    l2 = raw.get("l2") if isinstance(raw.get("l2"), dict) else {}
    l3 = raw.get("l3") if isinstance(raw.get("l3"), dict) else {}
    if not (_is_empty_container(l2.get("positive")) and _is_empty_container(l2.get("negative"))):
        problems.append("L2 rules must be empty when a skill is born")
    if not _is_empty_container(l3.get("observations")):
        problems.append("L3 observations must be empty when a skill is born")
    risk = _as_text(reasoning.get("duplicate_risk")).lower()
    if risk == "high":
        problems.append(f"duplicate_risk is high (nearest: {reasoning.get('nearest_existing_skill')!r})")

    family_raw = raw.get("task_family")
    family = (
        [str(t) for t in family_raw if isinstance(t, str) and t.strip()]
        if isinstance(family_raw, list)
        else []
    )
    if task is not None:
        if family != [task]:
            notes.append(f"task_family {family} replaced by [{task!r}] (Add works on one task)")
        family = [task]
    if not family:
        problems.append("task_family must be a non-empty list of task names")

    if isinstance(candidate_obs_ids, Mapping):
        candidates = {int(k) for k, g in candidate_obs_ids.items() if g is not None and g > 0}
    else:
        candidates = {int(k) for k in candidate_obs_ids}
    raw_ids = decision.get("inspired_obs_ids")
    inspired: list[int] = []
    if not isinstance(raw_ids, list):
        raw_ids = []
        problems.append("inspired_obs_ids must be a list of observation ids")
    for v in raw_ids:
        oid = _as_int(v)
        if oid is None or oid not in candidates:
            rejected.append(f"inspired_obs_id {v!r} is not a candidate observation with gain > 0; dropped")
        elif oid not in inspired:
            inspired.append(oid)
    if not inspired and isinstance(decision.get("inspired_obs_ids"), list):
        problems.append("no inspired_obs_ids among the candidate observations")
    if problems:
        rejected.extend(problems)
        return AddDecision("no_add", None, [], reasoning, requested, rejected, notes)
    skill = NewSkill(sid, family, structure, condition)
    return AddDecision("add", skill, inspired, reasoning, requested, rejected, notes)


# ----- diagnose -------------------------------------------------------------------------------
@dataclass
class DescriptionUpdate:
    mode: str
    """"overwrite" or "append"."""
    text: str


@dataclass
class LeafAssignment:
    """One decision for a rule-free observation.

    ``decision`` is "match_existing" (``leaf_id``, optional ``description_update``), "new_leaf"
    (``polarity``, ``claim``, ``description``) or "no_leaf".
    """

    obs_id: int
    decision: str
    leaf_id: str | None = None
    description_update: DescriptionUpdate | None = None
    polarity: str | None = None
    claim: str | None = None
    description: str | None = None


@dataclass
class StandaloneLeaf:
    """A new leaf backed by several observations (at least two)."""

    polarity: str
    claim: str
    description: str
    supporting_obs_ids: list[int]


@dataclass
class DiagnoseResult:
    assignments: list[LeafAssignment]
    standalone: list[StandaloneLeaf]
    rejected: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    unresolved: list[int] = field(default_factory=list)
    """Observation ids (of those asked about) with no accepted decision: treated as ``no_leaf``."""


def _leaf_text_problems(claim: str, description: str) -> list[str]:
    out = claim_violations(claim)
    if not description:
        out.append("description is empty")
    else:
        out += rule_text_violations(description)
    return out


def _normalise_claim(raw: Any, notes: list[str], where: str) -> str:
    claim = _as_text(raw)
    norm = normalise_name(claim) if claim else claim
    if norm != claim and not claim_violations(norm):
        notes.append(f"{where}: claim {claim!r} normalised to {norm!r}")
        return norm
    return claim


def parse_diagnose(
    text: str,
    obs_ids: Collection[int],
    leaf_ids: Collection[str],
    context_obs_ids: Collection[int] = (),
    gains: Mapping[int, float | None] | None = None,
) -> DiagnoseResult:
    """Parse a ``diagnose`` answer about the rule-free observations ``obs_ids``.

    Leaf claims must be snake_case of 1-4 words and claims/descriptions must pass
    :func:`~autorobotist.skills.rules.rule_text_violations`; a leaf that fails is rejected with the
    reason.  A ``description_update`` that fails is dropped while the match is kept.  Standalone leaves
    need at least two distinct supporting ids from ``obs_ids`` ∪ ``context_obs_ids``.  With ``gains``
    (obs_id → gain), a new positive leaf needs gain > 0 and a new negative leaf gain < 0 (unknown
    gains are not checked); a standalone leaf's supporting observation whose gain has the wrong sign is
    dropped (with a note) before the two-observation rule is applied.  Whether supporting observations
    belong to the skill is checked when the result is applied (:meth:`SkillLibrary.apply_diagnosis`).
    """
    doc, notes = extract_doc(text, "leaf_assignments", "diagnose")
    if not _has(doc, "leaf_assignments") and "standalone_new_leaves" not in doc:
        raise ParseError(
            f"diagnose answer has neither 'leaf_assignments' nor 'standalone_new_leaves' "
            f"(keys: {sorted(doc)})"
        )
    items = _top_list(doc, "leaf_assignments", "diagnose", notes) if _has(doc, "leaf_assignments") else []
    stand_items = (
        _top_list(doc, "standalone_new_leaves", "diagnose") if "standalone_new_leaves" in doc else []
    )
    asked = {int(o) for o in obs_ids}
    leaves = set(leaf_ids)
    rejected: list[str] = []
    out: list[LeafAssignment] = []
    done: set[int] = set()

    def gain_sign_problem(oid: int, polarity: str) -> str | None:
        if gains is None or gains.get(oid) is None:
            return None
        g = gains[oid]
        assert g is not None
        if polarity == "positive" and not g > 0:
            return f"a positive leaf needs gain > 0, obs {oid} has gain {g:.3f}"
        if polarity == "negative" and not g < 0:
            return f"a negative leaf needs gain < 0, obs {oid} has gain {g:.3f}"
        return None

    for pos, item in enumerate(items):
        where = f"leaf_assignments[{pos}]"
        if not isinstance(item, dict):
            rejected.append(f"{where}: not a JSON object")
            continue
        oid = _as_int(item.get("obs_id"))
        if oid is None or oid not in asked:
            rejected.append(
                f"{where}: obs_id {item.get('obs_id')!r} is not one of the observations asked about"
            )
            continue
        if oid in done:
            rejected.append(f"{where}: second decision for obs {oid} (kept the first)")
            continue
        decision = normalise_name(_as_text(item.get("decision")))
        if decision == "match_existing":
            leaf_id = _as_opt_str(item.get("leaf_id"))
            if leaf_id not in leaves:
                hit, how = match_id(leaf_id, leaves)
                if hit is not None:
                    notes.append(f"{where}: leaf {how}")
                    leaf_id = hit
            if leaf_id not in leaves:
                rejected.append(f"{where}: obs {oid}: leaf_id {leaf_id!r} is not an existing leaf")
                continue
            update = None
            raw_up = item.get("description_update")
            if isinstance(raw_up, dict):
                mode = _as_opt_str(raw_up.get("mode"))
                utext = _as_opt_str(raw_up.get("text"))
                if mode is not None and utext is not None:
                    mode = mode.lower()
                    problems = [] if mode in UPDATE_MODES else [f"mode {mode!r} is not overwrite/append"]
                    problems += rule_text_violations(utext)
                    if problems:
                        rejected.append(
                            f"{where}: obs {oid}: description_update dropped: " + "; ".join(problems)
                        )
                    else:
                        update = DescriptionUpdate(mode, utext)
            out.append(LeafAssignment(oid, decision, leaf_id=leaf_id, description_update=update))
        elif decision == "new_leaf":
            polarity = _as_text(item.get("polarity")).lower()
            claim = _normalise_claim(item.get("claim"), notes, where)
            description = _as_text(item.get("description"))
            problems = (
                []
                if polarity in POLARITIES
                else [f"polarity {item.get('polarity')!r} is not positive/negative"]
            )
            problems += _leaf_text_problems(claim, description)
            sign = gain_sign_problem(oid, polarity) if not problems else None
            if sign:
                problems.append(sign)
            if problems:
                rejected.append(f"{where}: obs {oid}: new leaf rejected: " + "; ".join(problems))
                continue
            out.append(LeafAssignment(oid, decision, polarity=polarity, claim=claim, description=description))
        elif decision == "no_leaf":
            out.append(LeafAssignment(oid, decision))
        else:
            rejected.append(
                f"{where}: obs {oid}: decision {item.get('decision')!r} is not one of {DIAGNOSE_DECISIONS}"
            )
            continue
        done.add(oid)

    allowed_support = asked | {int(o) for o in context_obs_ids}
    standalone: list[StandaloneLeaf] = []
    for pos, item in enumerate(stand_items):
        where = f"standalone_new_leaves[{pos}]"
        if not isinstance(item, dict):
            rejected.append(f"{where}: not a JSON object")
            continue
        polarity = _as_text(item.get("polarity")).lower()
        claim = _normalise_claim(item.get("claim"), notes, where)
        description = _as_text(item.get("description"))
        problems = (
            [] if polarity in POLARITIES else [f"polarity {item.get('polarity')!r} is not positive/negative"]
        )
        problems += _leaf_text_problems(claim, description)
        support: list[int] = []
        raw_support = item.get("supporting_obs_ids")
        for v in raw_support if isinstance(raw_support, list) else []:
            oid = _as_int(v)
            if oid is None or oid not in allowed_support:
                notes.append(f"{where}: supporting obs {v!r} is not among the observations shown; dropped")
            elif polarity in POLARITIES and (sign := gain_sign_problem(oid, polarity)):
                notes.append(f"{where}: supporting obs {oid} dropped: {sign}")  # the sign is checked
            elif oid not in support:
                support.append(oid)
        if len(support) < 2:
            problems.append(f"needs at least 2 distinct supporting observations, got {len(support)}")
        if problems:
            rejected.append(f"{where}: standalone leaf rejected: " + "; ".join(problems))
            continue
        standalone.append(StandaloneLeaf(polarity, claim, description, support))
    unresolved = sorted(asked - done)
    return DiagnoseResult(out, standalone, rejected, notes, unresolved)


# ----- merge ----------------------------------------------------------------------------------
@dataclass
class MergeCluster:
    group_label: str
    skill_ids: list[str]
    reason: str = ""


@dataclass
class MergeResult:
    clusters: list[MergeCluster]
    rejected: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def parse_merge(text: str, skill_ids: Collection[str]) -> MergeResult:
    """Parse a ``merge`` answer.

    A cluster is rejected when it has fewer than 2 distinct ids, names an unknown skill, reuses an
    id already placed in an earlier cluster, or has a group_label that is not snake_case of at most
    3 words (spaces and hyphens are normalised to '_' first, with a note).
    """
    doc, notes = extract_doc(text, "clusters", "merge")
    items = _top_list(doc, "clusters", "merge", notes)
    known = set(skill_ids)
    used: set[str] = set()
    clusters: list[MergeCluster] = []
    rejected: list[str] = []
    for pos, item in enumerate(items):
        where = f"clusters[{pos}]"
        if not isinstance(item, dict):
            rejected.append(f"{where}: not a JSON object")
            continue
        raw_ids = item.get("skill_ids")
        if not isinstance(raw_ids, list):
            rejected.append(f"{where}: skill_ids must be a list")
            continue
        ids: list[str] = []
        for v in raw_ids:
            s = _as_text(v)
            if s not in known:
                hit, how = match_id(s, known)
                if hit is not None:
                    notes.append(f"{where}: skill {how}")
                    s = hit
            if s not in ids:
                ids.append(s)
        problems: list[str] = []
        unknown = [s for s in ids if s not in known]
        if unknown:
            problems.append(f"unknown skill ids {unknown}")
        if len(ids) < 2:
            problems.append(f"a cluster needs at least 2 distinct skills, got {len(ids)}")
        reused = [s for s in ids if s in used]
        if reused:
            problems.append(f"skills {reused} already belong to an earlier cluster")
        label = _as_text(item.get("group_label"))
        norm = normalise_name(label) if label else label
        if norm != label and not group_label_violations(norm):
            notes.append(f"{where}: group_label {label!r} normalised to {norm!r}")
            label = norm
        problems += group_label_violations(label)
        if problems:
            rejected.append(f"{where}: cluster rejected: " + "; ".join(problems))
            continue
        used.update(ids)
        clusters.append(MergeCluster(label, ids, _as_text(item.get("reason"))))
    return MergeResult(clusters, rejected, notes)
