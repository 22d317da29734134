"""Prompt templates (``autorobotist/prompts/*.txt``) and the builders that fill them from contexts.

Templates are plain text with ``{name}`` placeholders (lower-case identifiers, optionally with a
format spec such as ``{parent_fitness:.3f}`` as in the paper's Appendix A; ``<BODY_REQUIREMENTS>``
stands for ``{body_requirements}``); any other brace text, such as the JSON schemas, is left alone.
:func:`render` substitutes in one pass and fails loudly when a field is missing.  A
:class:`TemplateSet` is the set of templates a run uses: the package's (``prompts/*.txt``) or a
researcher's own folder (``--prompts DIR``), every placeholder checked when the set is loaded.
The ``render_*`` builders take the context dicts of docs/llm-operations.md and return the prompt
text: bodies as integer matrices, skills with ``leaf_id=...`` listed, history entries with
child_fitness / voxel_diff / child_body.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable, Mapping, Sequence
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from autorobotist.design.body import Body
from autorobotist.skills.library import json_text
from autorobotist.skills.prompt_a4 import a4_text

TEMPLATE_NAMES: tuple[str, ...] = (
    "voxel_legend",
    "body_requirements",
    "propose_init",
    "propose",
    "attribute",
    "add",
    "diagnose",
    "merge",
    "transfer_same_grid",
    "transfer_cross_grid",
    "reference_same_grid",
    "reference_cross_grid",
)
_PLACEHOLDER = re.compile(r"\{([a-z_][a-z0-9_]*)(?::([^{}\n]*))?\}")
BODY_REQUIREMENTS_MARKER = "<BODY_REQUIREMENTS>"
"""The paper's Appendix A spelling of the shared body-requirements block."""

#: Placeholders each template may use (what the builders supply).
TEMPLATE_FIELDS: dict[str, frozenset[str]] = {
    "voxel_legend": frozenset(),
    "body_requirements": frozenset({"grid_size"}),
    "propose_init": frozenset({"task", "task_desc", "n_designs", "grid_size", "voxel_legend", "body_requirements",
                               "transfer_context_block", "library_block", "static_reference_block"}),
    "propose": frozenset({"task", "task_desc", "grid_size", "n_designs", "mutation_range", "parent_body",
                          "parent_fitness", "skill_assignments_block", "history_block", "transfer_context_block",
                          "static_reference_block", "voxel_legend", "body_requirements"}),
    "attribute": frozenset({"skills_block", "designs_block"}),
    "add": frozenset({"task", "task_name", "n_high", "n_low", "high_designs", "low_designs",
                      "existing_skills_block", "low_skill_hint"}),
    "diagnose": frozenset({"skill_id", "l1_condition", "leaves_json", "unassigned_json", "context_json", "gen_mean",
                           "gen_p25", "cold_start_note"}),
    "merge": frozenset({"skills_full_content"}),
    "transfer_same_grid": frozenset({"current_env", "current_grid", "source_grid", "source_exp"}),
    "transfer_cross_grid": frozenset({"current_env", "current_grid", "source_grid", "source_exp"}),
    "reference_same_grid": frozenset(),
    "reference_cross_grid": frozenset({"source_grid"}),
}
#: Placeholders a template must use: without them the operation cannot work.
REQUIRED_FIELDS: dict[str, frozenset[str]] = {
    "propose_init": frozenset({"n_designs"}),
    "propose": frozenset({"n_designs", "parent_body", "skill_assignments_block"}),
    "attribute": frozenset({"skills_block", "designs_block"}),
    "add": frozenset({"high_designs"}),
    "diagnose": frozenset({"leaves_json", "unassigned_json"}),
    "merge": frozenset({"skills_full_content"}),
}

COLD_START_NOTE = (
    "Cold-start note: some observations come from the initial population and have no parent, so their "
    "gain is null. Judge those by fitness against gen_mean and p25, and create a leaf from them only "
    "when the structural pattern is clear."
)
NO_SKILL_HINT = (
    "- The library has no skill for this task yet, so a first clear archetype is especially valuable."
)
FEW_SKILLS_HINT = (
    "- The library has only {n} skill(s) for this task so far; "
    "adding a clearly distinct archetype is welcome."
)
FEW_SKILLS = 3


class TemplateError(KeyError):
    """A template is unknown or a field needed to render it is missing."""

    def __str__(self) -> str:
        return str(self.args[0])


class PromptContextError(ValueError):
    """A context dict lacks a key of the operation contract or has a value of the wrong kind."""


# ----- templates ------------------------------------------------------------------------------
PROMPT_SETS: tuple[str, ...] = ("project", "paper")
"""The shipped template sets: ``project`` (``prompts/*.txt``, this project's wording) and ``paper``
(``prompts/paper/*.txt``, the paper's Appendix A templates verbatim)."""


@cache
def load_template(name: str, prompt_set: str = "project") -> str:
    """The text of template ``name`` (without ``.txt``) of the shipped set ``prompt_set`` (:data:`PROMPT_SETS`)."""
    if name not in TEMPLATE_NAMES:
        raise TemplateError(f"unknown prompt template {name!r}; known: {list(TEMPLATE_NAMES)}")
    if prompt_set not in PROMPT_SETS:
        raise TemplateError(f"unknown prompt set {prompt_set!r}; known: {list(PROMPT_SETS)}")
    where = ("prompts",) if prompt_set == "project" else ("prompts", prompt_set)
    path = resources.files("autorobotist").joinpath(*where, f"{name}.txt")
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise TemplateError(f"prompt template file {'/'.join(where)}/{name}.txt is missing from the package") from exc


def placeholders(text: str) -> set[str]:
    """The placeholder names used in a template text (``<BODY_REQUIREMENTS>`` counts as body_requirements)."""
    found = {m.group(1) for m in _PLACEHOLDER.finditer(text)}
    if BODY_REQUIREMENTS_MARKER in text:
        found.add("body_requirements")
    return found


#: Largest template file read from ``--prompts`` (the shipped ones are under 4 kB).
MAX_TEMPLATE_BYTES = 64 * 1024
#: Largest number in a placeholder's format spec (``{x:>12.3f}``): a width of 100,000,000 made every prompt 100 MB.
MAX_SPEC_NUMBER = 64
#: How often one placeholder may appear in a template (each copy of a library block is kilobytes).
MAX_PLACEHOLDER_USES = 8


def _bound_problems(text: str) -> list[str]:
    """Size, format-width and repetition bounds of a template text."""
    out = []
    if len(text) > MAX_TEMPLATE_BYTES:
        out.append(f"{len(text):,} characters is too long for a template (limit {MAX_TEMPLATE_BYTES:,})")
    found = list(_PLACEHOLDER.finditer(text))
    for m in found:
        if any(len(n) > 3 or int(n) > MAX_SPEC_NUMBER for n in re.findall(r"\d+", m.group(2) or "")):
            out.append(f"format spec {{{m.group(1)}:{m.group(2)[:40]}}} has a width or precision > {MAX_SPEC_NUMBER}")
    names = [m.group(1) for m in found]
    over = sorted({n for n in names if names.count(n) > MAX_PLACEHOLDER_USES})
    if over:
        out.append(f"field(s) {over} used more than {MAX_PLACEHOLDER_USES} times")
    return out


def template_problems(name: str, text: str) -> list[str]:
    """Why ``text`` cannot serve as template ``name``: unknown placeholders, missing required ones, and
    the bounds (:data:`MAX_TEMPLATE_BYTES`, :data:`MAX_SPEC_NUMBER`, :data:`MAX_PLACEHOLDER_USES`)."""
    used = placeholders(text)
    out = _bound_problems(text)
    unknown = sorted(used - TEMPLATE_FIELDS[name])
    if unknown:
        out.append(f"unknown field(s) {unknown} (this template can use {sorted(TEMPLATE_FIELDS[name])})")
    missing = sorted(REQUIRED_FIELDS.get(name, frozenset()) - used)
    if missing:
        out.append(f"missing required field(s) {missing}")
    return out


#: Optional placeholders whose absence makes a run lose context it has: (template, field) → when it is needed.
RUN_CONTEXT_FIELDS: dict[tuple[str, str], str] = {
    ("propose_init", "transfer_context_block"): "transfer",
    ("propose_init", "library_block"): "transfer",
    ("propose_init", "static_reference_block"): "reference",
    ("propose", "transfer_context_block"): "transfer",
    ("propose", "static_reference_block"): "reference",
    ("propose", "history_block"): "history",
}


def lost_context(templates: TemplateSet, transfer: bool, reference: bool, history: bool = True,
                 cold_start_context: bool = True) -> list[str]:
    """One warning per template of the set that lacks a placeholder this run fills: e.g. the paper's Appendix A
    ``propose_init`` has no transfer-context block, so a transfer run whose cold start shows the transfer
    context (``cold_start_context``, the agent's ``transfer_init_context``) would silently lose it."""
    need = {"transfer": transfer, "reference": transfer and reference, "history": history}
    out = []
    for (name, fld), when in RUN_CONTEXT_FIELDS.items():
        if name == "propose_init" and not cold_start_context:
            continue
        if need[when] and fld not in placeholders(templates.text(name)):
            out.append(f"prompt template {name}.txt of {templates.source} has no {{{fld}}} placeholder: this "
                       f"run's {fld.replace('_block', '').replace('_', ' ')} will not reach the model")
    return out


def _read_template_file(path: Path) -> str:
    """A ``--prompts`` file's text; a FIFO, a device, an oversized or a non-UTF-8 file is a TemplateError naming it."""
    try:
        if not path.is_file():  # a FIFO would block start-up forever
            raise TemplateError(f"--prompts {path}: not a regular file")
        size = path.stat().st_size
        if size > MAX_TEMPLATE_BYTES:
            raise TemplateError(f"--prompts {path}: {size:,} bytes is too large for a template "
                                f"(limit {MAX_TEMPLATE_BYTES:,})")
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise TemplateError(f"--prompts {path}: not a UTF-8 text file") from None
    except OSError as exc:
        raise TemplateError(f"--prompts {path}: cannot be read ({exc.strerror or exc})") from None


class TemplateSet:
    """The prompt templates of one run: ``name → text`` plus where they came from.

    :meth:`package` is a shipped set (:data:`PROMPT_SETS`); :meth:`from_dir` reads ``<name>.txt`` files from
    a folder, every file overriding the template of that name of the shipped set ``base`` (the others stay
    that set's).  Every template is checked with :func:`template_problems` when the set is built; unknown
    ``*.txt`` files in the folder are an error too, so a misspelt file name never goes unnoticed.
    """

    def __init__(self, texts: Mapping[str, str], source: str = "package", overridden: Sequence[str] = (),
                 base: str = "project"):
        self.texts = dict(texts)
        self.source = source
        self.overridden = sorted(overridden)
        self.base = base
        """The shipped set the templates not overridden come from."""
        problems = [f"{n}.txt: {p}" for n in TEMPLATE_NAMES for p in template_problems(n, self.texts[n])]
        if problems:
            raise TemplateError(f"prompt templates from {source}: " + "; ".join(problems))

    @classmethod
    def package(cls, prompt_set: str = "project") -> TemplateSet:
        """The shipped set ``prompt_set``: its source is ``package`` (``project``) or the set's name (``paper``)."""
        return cls({n: load_template(n, prompt_set) for n in TEMPLATE_NAMES},
                   "package" if prompt_set == "project" else prompt_set, base=prompt_set)

    @classmethod
    def for_run(cls, folder: str | Path | None, prompt_set: str = "project") -> TemplateSet:
        """A run's set: the shipped ``prompt_set``, with the files of ``folder`` (``--prompts``) over it."""
        return cls.from_dir(folder, prompt_set) if folder else cls.package(prompt_set)

    @classmethod
    def from_dir(cls, folder: str | Path, base: str = "project") -> TemplateSet:
        d = Path(folder)
        if not d.is_dir():
            raise TemplateError(f"--prompts {d}: not a folder of prompt templates (<name>.txt)")
        files = {p.stem: p for p in sorted(d.glob("*.txt"))}
        unknown = sorted(set(files) - set(TEMPLATE_NAMES))
        if unknown:
            raise TemplateError(f"--prompts {d}: unknown template file(s) {[f + '.txt' for f in unknown]}; "
                                f"known names: {list(TEMPLATE_NAMES)}")
        if not files:
            raise TemplateError(f"--prompts {d}: no <name>.txt template files; known names: {list(TEMPLATE_NAMES)}")
        texts = {n: load_template(n, base) for n in TEMPLATE_NAMES}
        for n, p in files.items():
            texts[n] = _read_template_file(p)
        return cls(texts, str(d), list(files), base)

    def text(self, name: str) -> str:
        if name not in self.texts:
            raise TemplateError(f"unknown prompt template {name!r}; known: {list(TEMPLATE_NAMES)}")
        return self.texts[name]

    def hashes(self) -> dict[str, str]:
        """sha256 of every template text (what the run records)."""
        return {n: hashlib.sha256(self.texts[n].encode("utf-8")).hexdigest() for n in sorted(self.texts)}

    def describe(self) -> dict[str, Any]:
        """``{source, overridden, sha256}`` (and ``base``, the shipped set under ``--prompts`` files, when it is
        not ``project``): stored in the run and shown by the report."""
        out: dict[str, Any] = {"source": self.source, "overridden": list(self.overridden), "sha256": self.hashes()}
        if self.base != "project" and self.source != self.base:
            out["base"] = self.base
        return out


def _text(name: str, templates: TemplateSet | None) -> str:
    return templates.text(name) if templates is not None else load_template(name)


def template_fields(name: str) -> set[str]:
    """The placeholder names of template ``name``."""
    return placeholders(load_template(name))


def unrendered_placeholders(text: str) -> list[str]:
    """Placeholder-looking ``{name}`` spans left in ``text`` (empty for a fully rendered prompt)."""
    return [m.group(1) for m in _PLACEHOLDER.finditer(text)]


def _fill(value: Any, spec: str | None) -> str:
    if spec:
        try:
            return format(float(value), spec)
        except (TypeError, ValueError):
            return str(value)
    return str(value)


def render(name: str, templates: TemplateSet | None = None, **fields: Any) -> str:
    """Fill template ``name``; raises :class:`TemplateError` naming every missing field.

    Substituted values are not scanned again, so braces inside them are safe.  Extra fields are ignored.
    A format spec (``{x:.3f}``) is applied to values that read as numbers.
    """
    text = _text(name, templates)
    if BODY_REQUIREMENTS_MARKER in text:
        text = text.replace(BODY_REQUIREMENTS_MARKER, "{body_requirements}")
    missing = sorted({m.group(1) for m in _PLACEHOLDER.finditer(text)} - fields.keys())
    if missing:
        raise TemplateError(f"template {name!r} needs field(s) {missing}")
    return _PLACEHOLDER.sub(lambda m: _fill(fields[m.group(1)], m.group(2)), text)


# ----- value formatting -----------------------------------------------------------------------
def format_body(body: Body | Sequence[Sequence[int]] | np.ndarray) -> str:
    """An integer matrix, one row per line, in JSON list-of-lists syntax."""
    rows = body.to_list() if isinstance(body, Body) else [[int(v) for v in row] for row in body]
    lines = ["[" + ", ".join(str(v) for v in row) + "]" for row in rows]
    return "[" + ",\n ".join(lines) + "]"


def format_number(x: Any, signed: bool = False) -> str:
    """``x`` with 3 decimals ("n/a" for None)."""
    if x is None:
        return "n/a"
    return f"{float(x):+.3f}" if signed else f"{float(x):.3f}"


def format_grid(x: Any) -> str:
    """A grid label: 5 → "5x5"; strings are kept."""
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return f"{int(x)}x{int(x)}"
    return str(x)


def format_voxel_diff(diff: Any) -> str:
    """A voxel diff as "(row,col) old->new; ..." from [row, col, old, new] items or dicts."""
    if diff is None:
        return "(none)"
    if isinstance(diff, str):
        return diff
    parts: list[str] = []
    for d in diff:
        if isinstance(d, Mapping):
            r = d.get("row", d.get("r"))
            c = d.get("col", d.get("c"))
            old = d.get("old", d.get("before", d.get("parent")))
            new = d.get("new", d.get("after", d.get("child")))
            parts.append(f"({r},{c}) {old}->{new}")
        elif isinstance(d, Sequence) and len(d) == 4:
            r, c, old, new = d
            parts.append(f"({r},{c}) {old}->{new}")
        else:
            parts.append(str(d))
    return "; ".join(parts) if parts else "(no change)"


def _need(ctx: Mapping[str, Any], key: str, op: str) -> Any:
    if key not in ctx:
        raise PromptContextError(f"{op} context lacks key {key!r} (has {sorted(ctx)})")
    return ctx[key]


def _l1_lines(l1: Mapping[str, Any] | None, pad: str) -> list[str]:
    if not l1:
        return [f"{pad}L1: (none)"]
    return [f"{pad}L1 structure: {l1.get('structure', '')}", f"{pad}L1 condition: {l1.get('condition', '')}"]


def _leaf_line(leaf: Mapping[str, Any], pad: str) -> list[str]:
    head = (
        f"{pad}- leaf_id={leaf.get('leaf_id')} | claim={leaf.get('claim')} | "
        f"avg_gain={format_number(leaf.get('avg_gain'), signed=True)} | support={leaf.get('support', 0)}"
    )
    return [head, f"{pad}  {leaf.get('description', '')}"]


def _leaves_block(leaves: Sequence[Mapping[str, Any]], pad: str) -> list[str]:
    """Positive and negative rules; a contested rule (evidence against its polarity) is listed apart."""
    out: list[str] = []
    for polarity, title in (("positive", "L2 positive rules"), ("negative", "L2 negative rules")):
        chosen = [lf for lf in leaves if lf.get("polarity") == polarity and not lf.get("contested")]
        out.append(f"{pad}{title}:")
        if chosen:
            for lf in chosen:
                out += _leaf_line(lf, pad + "  ")
        else:
            out.append(f"{pad}  (none yet)")
    contested = [lf for lf in leaves if lf.get("contested")]
    if contested:
        out.append(f"{pad}L2 contested rules (stated as positive or negative, but their mean gain now has the "
                   "opposite sign; neither build on them nor avoid them on their word):")
        for lf in contested:
            out += _leaf_line({**lf, "claim": f"{lf.get('claim')} (stated {lf.get('polarity')})"}, pad + "  ")
    return out


def skills_block(skills: Sequence[Mapping[str, Any]]) -> str:
    """Skills as in attribute/add contexts: id, L1 and top positive leaves."""
    if not skills:
        return "(no skills yet)"
    lines: list[str] = []
    for s in skills:
        lines.append(f"- skill_id={s.get('skill_id')}")
        lines += _l1_lines(s.get("l1"), "  ")
        tops = s.get("top_positive_leaves") or []
        lines.append("  top_positive_leaves:")
        if tops:
            for lf in tops:
                lines += _leaf_line(lf, "    ")
        else:
            lines.append("    (none yet)")
    return "\n".join(lines)


def designs_block(designs: Sequence[Mapping[str, Any]]) -> str:
    return (
        "\n\n".join(
            f"Design local_index={d.get('local_index', i)}:\n{format_body(d['body'])}"
            for i, d in enumerate(designs)
        )
        or "(no designs)"
    )


def _obs_block(items: Sequence[Mapping[str, Any]]) -> str:
    if not items:
        return "(none)"
    out = []
    for it in items:
        head = (
            f"obs_id={it.get('obs_id')} fitness={format_number(it.get('fitness'))} "
            f"gain={format_number(it.get('gain'), signed=True)}"
        )
        out.append(f"{head}\n{format_body(it['body'])}")
    return "\n\n".join(out)


def _mutation_range(value: Any) -> str:
    if isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2:
        lo, hi = int(value[0]), int(value[1])
        return f"exactly {lo}" if lo == hi else f"between {lo} and {hi}"
    return str(value)


def _shared(grid_size: int, templates: TemplateSet | None = None) -> dict[str, str]:
    return {
        "voxel_legend": _text("voxel_legend", templates).rstrip("\n"),
        "body_requirements": render("body_requirements", templates, grid_size=grid_size).rstrip("\n"),
    }


def _finish(text: str) -> str:
    return re.sub(r"\n{3,}", "\n\n", text).rstrip() + "\n"


# ----- builders -------------------------------------------------------------------------------
def _library_block(skills: Sequence[Mapping[str, Any]] | None, templates: TemplateSet | None) -> str:
    """The imported skills shown to a transfer run's cold start (L1 and L2 rules with leaf ids)."""
    if not skills:
        return ""
    lines = ["Skills of the imported library (L1 archetype and L2 rules):"]
    for s in skills:
        lines.append(f"- skill_id={s.get('skill_id')}")
        lines += _l1_lines(s.get("l1"), "  ")
        lines += _leaves_block(s.get("leaves") or [], "  ")
    lines.append("Build some of the designs as instances of these archetypes and their positive rules, adapted "
                 "to this grid.")
    return "\n".join(lines) + "\n\n"


def render_propose_init(context: Mapping[str, Any], templates: TemplateSet | None = None) -> str:
    """Cold-start proposal prompt. Context: task, task_desc, grid_size, n_designs.

    A transfer run's context also holds ``transfer`` (mode, source grid, source experiment),
    ``skills`` (the imported skills' L1 and L2, as :meth:`Skill.slot_view`) and ``reference_bodies``;
    they fill the transfer-context, library and reference blocks (empty otherwise).
    """
    op = "propose_init"
    n = int(_need(context, "grid_size", op))
    task = _need(context, "task", op)
    transfer = context.get("transfer")
    return _finish(
        render(
            "propose_init",
            templates,
            task=task,
            task_desc=_need(context, "task_desc", op),
            n_designs=_need(context, "n_designs", op),
            grid_size=n,
            transfer_context_block=_transfer_block(transfer, task, n, templates),
            library_block=_library_block(context.get("skills"), templates),
            static_reference_block=_reference_block(context.get("reference_bodies") or [], transfer, n, templates),
            **_shared(n, templates),
        )
    )


def _slot_block(slot: Mapping[str, Any], no_l2l3: bool) -> list[str]:
    idx = slot.get("slot_index")
    sid = slot.get("skill_id")
    if sid is None or slot.get("l1") is None:
        return [
            f"Slot {idx}: no skill assigned; make a small exploratory edit you judge promising "
            "(based_on_skill and intended_leaf_id are null)."
        ]
    lines = [f"Slot {idx}: skill_id={sid}", *_l1_lines(slot.get("l1"), "  ")]
    if not no_l2l3:
        lines += _leaves_block(slot.get("leaves") or [], "  ")
    return lines


def _history_block(history: Sequence[Mapping[str, Any]]) -> str:
    if not history:
        return "(no earlier edits of this parent)"
    out = []
    for i, h in enumerate(history, 1):
        out.append(
            f"History {i}: child_fitness={format_number(h.get('child_fitness'))}\n"
            f"  voxel_diff: {format_voxel_diff(h.get('voxel_diff'))}\n"
            f"  child_body:\n{format_body(h['child_body'])}"
        )
    return "\n\n".join(out)


def _transfer_block(transfer: Mapping[str, Any] | None, task: str, grid_size: int,
                    templates: TemplateSet | None = None) -> str:
    if not transfer:
        return ""
    mode = transfer.get("mode")
    common = {
        "current_env": task,
        "current_grid": format_grid(grid_size),
        "source_grid": format_grid(transfer.get("source_grid", "unknown")),
        "source_exp": transfer.get("source_exp", "unknown"),
    }
    if mode == "same_grid":
        return render("transfer_same_grid", templates, **common).rstrip("\n") + "\n\n"
    if mode == "cross_grid":
        return render("transfer_cross_grid", templates, **common).rstrip("\n") + "\n\n"
    raise PromptContextError(f"transfer mode must be 'same_grid' or 'cross_grid', got {mode!r}")


def _reference_block(
    refs: Sequence[Mapping[str, Any]], transfer: Mapping[str, Any] | None, grid_size: int,
    templates: TemplateSet | None = None,
) -> str:
    if not refs:
        return ""
    sizes = {len(r["body"]) for r in refs}
    cross = (transfer or {}).get("mode") == "cross_grid" or any(s != grid_size for s in sizes)
    if cross:
        src = (transfer or {}).get("source_grid") or next(iter(sorted(sizes)))
        head = render("reference_cross_grid", templates, source_grid=format_grid(src))
    else:
        head = render("reference_same_grid", templates)
    bodies = "\n\n".join(
        f"Reference {i} (fitness = {format_number(r.get('fitness'))}):\n{format_body(r['body'])}"
        for i, r in enumerate(refs, 1)
    )
    return f"{head.rstrip()}\n\n{bodies}\n\n"


def render_propose(context: Mapping[str, Any], no_l2l3: bool = False, templates: TemplateSet | None = None) -> str:
    """Skill-conditioned mutation prompt (keys of docs/llm-operations.md, ``propose``).

    ``no_l2l3`` (ablation A4) keeps the L1 archetypes but omits the L2 rules and the L3 evidence
    (the exact-parent history).
    """
    op = "propose"
    n = int(_need(context, "grid_size", op))
    task = _need(context, "task", op)
    slots = _need(context, "slots", op)
    history = _need(context, "history", op)
    transfer = _need(context, "transfer", op)
    slot_lines: list[str] = []
    for s in slots:
        slot_lines += _slot_block(s, no_l2l3)
    hist = "(not shown in this configuration)" if no_l2l3 else _history_block(history)
    text = _finish(
        render(
            "propose",
            templates,
            task=task,
            task_desc=_need(context, "task_desc", op),
            grid_size=n,
            n_designs=_need(context, "n_designs", op),
            mutation_range=_mutation_range(_need(context, "mutation_range", op)),
            parent_body=format_body(_need(context, "parent_body", op)),
            parent_fitness=format_number(_need(context, "parent_fitness", op)),
            skill_assignments_block="\n".join(slot_lines) or "(no slots)",
            history_block=hist,
            transfer_context_block=_transfer_block(transfer, task, n, templates),
            static_reference_block=_reference_block(context.get("reference_bodies") or [], transfer, n, templates),
            **_shared(n, templates),
        )
    )
    return a4_text(text) if no_l2l3 else text


def render_attribute(context: Mapping[str, Any], templates: TemplateSet | None = None) -> str:
    """Attribution prompt.

    Context: skills [{skill_id, l1, top_positive_leaves}], designs [{local_index, body}].
    """
    op = "attribute"
    return _finish(
        render(
            "attribute",
            templates,
            skills_block=skills_block(_need(context, "skills", op)),
            designs_block=designs_block(_need(context, "designs", op)),
        )
    )


def render_add(context: Mapping[str, Any], templates: TemplateSet | None = None) -> str:
    """Add prompt. Context: task, high, low, existing (optional ``low_skill_hint`` overrides the hint)."""
    op = "add"
    existing = _need(context, "existing", op)
    high = _need(context, "high", op)
    low = _need(context, "low", op)
    if "low_skill_hint" in context:
        hint = str(context["low_skill_hint"] or "")
    elif not existing:
        hint = NO_SKILL_HINT
    elif len(existing) < FEW_SKILLS:
        hint = FEW_SKILLS_HINT.format(n=len(existing))
    else:
        hint = ""
    return _finish(
        render(
            "add",
            templates,
            task=_need(context, "task", op),
            task_name=_need(context, "task", op),
            n_high=len(high),
            n_low=len(low),
            high_designs=_obs_block(high),
            low_designs=_obs_block(low),
            existing_skills_block=skills_block(existing),
            low_skill_hint=hint,
        )
    )


def render_diagnose(context: Mapping[str, Any], templates: TemplateSet | None = None) -> str:
    """Diagnose prompt (keys of docs/llm-operations.md; optional ``cold_start_note`` overrides the note)."""
    op = "diagnose"
    unassigned = _need(context, "unassigned", op)
    if "cold_start_note" in context:
        note = str(context["cold_start_note"] or "")
    elif any(o.get("gain") is None for o in unassigned):
        note = COLD_START_NOTE
    else:
        note = ""
    return _finish(
        render(
            "diagnose",
            templates,
            skill_id=_need(context, "skill_id", op),
            l1_condition=_need(context, "l1_condition", op),
            leaves_json=json_text(list(_need(context, "leaves", op)), sort_keys=False),
            unassigned_json=json_text(list(unassigned), sort_keys=False),
            context_json=json_text(list(_need(context, "context_obs", op)), sort_keys=False),
            gen_mean=format_number(_need(context, "gen_mean", op)),
            gen_p25=format_number(_need(context, "gen_p25", op)),
            cold_start_note=note,
        )
    )


def render_merge(context: Mapping[str, Any], templates: TemplateSet | None = None) -> str:
    """Merge prompt. Context: skills [{skill_id, task_family, l1}]."""
    op = "merge"
    lines: list[str] = []
    for s in _need(context, "skills", op):
        lines.append(f"- skill_id={s.get('skill_id')}")
        lines.append(f"  task_family: {', '.join(s.get('task_family') or [])}")
        lines += _l1_lines(s.get("l1"), "  ")
    return _finish(render("merge", templates, skills_full_content="\n".join(lines) or "(no skills)"))


RENDERERS: dict[str, Callable[..., str]] = {
    "propose_init": render_propose_init,
    "propose": render_propose,
    "attribute": render_attribute,
    "add": render_add,
    "diagnose": render_diagnose,
    "merge": render_merge,
}


def render_operation(operation: str, context: Mapping[str, Any], no_l2l3: bool = False,
                     templates: TemplateSet | None = None) -> str:
    """The prompt for ``operation`` (one of :data:`RENDERERS`) rendered from ``context``.

    ``templates`` is the run's :class:`TemplateSet` (None: the package's templates).
    """
    if operation not in RENDERERS:
        raise TemplateError(f"unknown operation {operation!r}; known: {sorted(RENDERERS)}")
    if operation == "propose":
        return render_propose(context, no_l2l3=no_l2l3, templates=templates)
    return RENDERERS[operation](context, templates=templates)
