"""Summary tables of an experiment in the paper's format, as Markdown and CSV.

- ``table1`` (the paper's Table 1, 5×5 cold start): one row per task; GA and Auto-Robotist maximal
  fitness f(B), Δ = Auto-Robotist − GA, convergence speedup S and lead fraction L of Auto-Robotist
  against GA.
- ``table2`` (Table 2, 10×10 transfer): upsampled 5×5 elites of GA and Auto-Robotist; full 10×10
  search with GA, Auto-Robotist without and with the reference design; Δ, S, L of *w/ ref* vs GA.
- ``variants`` (e.g. the Pusher ablations): best fitness per variant and its change relative to a
  reference variant.

Every cell is a :class:`~autorobotist.report.metrics.Summary` over seeds: one seed prints the value,
several print ``mean ± h`` with ``h`` the half-width of the 95% Student-t interval
(:func:`~autorobotist.report.metrics.summarise`).  Δ, S and L are computed per seed on the runs of
both methods with that seed and then summarised (:func:`~autorobotist.report.metrics.compare_seeds`).
Only finished runs enter the tables; missing or unfinished runs are listed in the notes.

Every table names what answered the agent columns' LLM calls (:mod:`autorobotist.llm.describe`): its
caption gives each agent column's backend and model (``offline heuristic — no language model`` when
none), and its CSV a ``<column>_llm`` column per agent column (``llm`` in the ``variants`` table).  A
cell whose seeds ran on different setups is flagged ``⚠ mixed LLM`` and a note lists which seed ran on
which.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from autorobotist.experiment.spec import ExperimentSpec
from autorobotist.llm.describe import AgentSetup
from autorobotist.report.metrics import Summary, best_so_far, compare_seeds, summarise
from autorobotist.run.summary import NOT_CONFIRMED, Confirmation, confirm_label
from autorobotist.tasks.registry import TASKS

DONE_STATUSES = ("finished", "exhausted")


@dataclass
class RunResult:
    """What the tables need from one run of the grid."""

    key: str
    task: str
    size: int
    variant: str
    seed: int
    status: str
    """Run store status (``finished``, ``exhausted``, ``running``, ...) or ``missing``."""
    fitness: list[float | None] = field(default_factory=list)
    """Per-evaluation fitness in evaluation order (None = failed), shape (E,)."""
    budget: int | None = None
    ga_share: float | None = None
    """Share of the run's Path A slots that fell back to GA mutation (None: no Path A slots)."""
    upkeep_share: float | None = None
    """Failed share of the run's library-upkeep calls (attribute, add, diagnose, merge; None: none made)."""
    upkeep: str = ""
    """Failed / made upkeep calls per operation, e.g. ``attribute 3/9; diagnose 4/12`` ("" when none failed)."""
    flag_share: float = 0.10
    """Threshold of :attr:`flagged` (the experiment's ``fallback_flag``; set by :func:`build_table`)."""
    setup: AgentSetup | None = None
    """What answered the run's LLM calls (None: a run of a method without one, e.g. the GA)."""
    confirmed: Confirmation | None = None
    """The run's best bodies on fresh seeds (``autorobotist confirm``; None: not confirmed)."""

    @property
    def confirmed_fitness(self) -> float | None:
        """The reported best body's mean fitness over its fresh seeds (None: not confirmed)."""
        best = self.confirmed.best if self.confirmed is not None else None
        return best.mean if best is not None else None

    @property
    def llm(self) -> str:
        """:attr:`setup` in words ("" for a run without an LLM backend)."""
        return self.setup.text() if self.setup is not None else ""

    @property
    def flagged(self) -> bool:
        """The GA-fallback share or the failed upkeep share is above :attr:`flag_share`."""
        return any(x is not None and x > self.flag_share for x in (self.ga_share, self.upkeep_share))

    @property
    def mostly_ga(self) -> bool:
        """The agent's Path A slots mostly fell back to GA: the run measures the GA, not the agent."""
        from autorobotist.run.summary import MOSTLY_GA

        return self.ga_share is not None and self.ga_share > MOSTLY_GA

    @property
    def failed(self) -> int:
        """Evaluations of the run that failed (no fitness)."""
        return sum(f is None for f in self.fitness)

    @property
    def complete(self) -> bool:
        return self.status in DONE_STATUSES and bool(self.fitness)

    @property
    def best(self) -> float:
        """f(E): best fitness of the run (-inf when nothing succeeded)."""
        return float(best_so_far(self.fitness)[-1]) if self.fitness else -math.inf


Results = dict[tuple[str, int, str, int], RunResult]
"""(task, size, variant, seed) -> RunResult."""


@dataclass
class Cell:
    """A table cell: a summary over seeds, or nothing."""

    summary: Summary | None = None
    signed: bool = False
    """Print a sign (Δ)."""
    bold: bool = False
    digits: int = 2
    """Decimals printed."""
    suffix: str = ""
    """Printed after the number (e.g. ``%``)."""
    flag: str = ""
    """Printed after the cell (e.g. ``⚠ mostly GA``) when some of its runs are not what the column claims."""
    empty: str = "—"
    """Printed when the cell has no number (``not confirmed`` in a confirmed-fitness column)."""

    @property
    def value(self) -> float | None:
        s = self.summary
        return s.mean if s is not None and s.n > 0 and math.isfinite(s.mean) else None

    def text(self) -> str:
        s = self.summary
        if s is None or s.n == 0 or not math.isfinite(s.mean):
            return self.empty
        digits = self.digits
        fmt = f"{{:+.{digits}f}}" if self.signed else f"{{:.{digits}f}}"
        out = fmt.format(s.mean)
        if s.n > 1:
            out += f" ± {(s.ci_high - s.ci_low) / 2:.{digits}f}"
        out += self.suffix
        out = f"**{out}**" if self.bold else out
        return f"{out} {self.flag}" if self.flag else out

    def csv(self, key: str) -> dict[str, object]:
        s = self.summary
        if s is None or s.n == 0:
            return {key: "", f"{key}_ci_low": "", f"{key}_ci_high": "", f"{key}_n": 0}

        def num(x: float) -> object:
            return round(x, 6) if math.isfinite(x) else ""

        return {key: num(s.mean), f"{key}_ci_low": num(s.ci_low), f"{key}_ci_high": num(s.ci_high), f"{key}_n": s.n}


def md_cell(text: str) -> str:
    """``text`` as one Markdown table cell: control characters gone, newlines as spaces, ``|`` escaped and
    HTML's ``& < >`` as entities (a variant label ``a|b<script>`` can neither split the row nor inject markup)."""
    from autorobotist.sanitize import strip_control

    flat = " ".join(strip_control(str(text)).split())
    return flat.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace("|", "\\|")


class Row(NamedTuple):
    """One table row."""

    labels: list[str]
    """Markdown labels (e.g. the task's family)."""
    csv_labels: list[str]
    """CSV labels, one per :attr:`Table.row_keys`."""
    cells: list[Cell]
    extra: dict[str, str]
    """CSV text columns after the numbers (:attr:`Table.extra_keys`), e.g. an agent column's LLM."""


@dataclass
class Table:
    """A rendered table: ``headers`` for Markdown, ``keys`` for CSV (one per numeric column)."""

    kind: str
    title: str
    caption: str
    row_headers: list[str]
    """Markdown headers of the label columns (e.g. ``Task``)."""
    row_keys: list[str]
    """CSV names of the label columns (e.g. ``task, size``)."""
    headers: list[str]
    keys: list[str]
    rows: list[Row] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    extra_keys: list[str] = field(default_factory=list)
    """CSV names of the text columns after the numbers (each row's :attr:`Row.extra`)."""

    def markdown(self) -> str:
        head = [md_cell(h) for h in [*self.row_headers, *self.headers]]
        align = ["---"] * len(self.row_headers) + ["---:"] * len(self.headers)
        lines = [f"### {self.title}", "", self.caption, "", "| " + " | ".join(head) + " |",
                 "|" + "|".join(align) + "|"]
        for labels, _, cells, _ in self.rows:
            lines.append("| " + " | ".join([*map(md_cell, labels), *(c.text() for c in cells)]) + " |")
        if not self.rows:
            lines.append("| " + " | ".join(["(no runs)"] + [""] * (len(head) - 1)) + " |")
        if self.notes:
            lines += ["", "Notes:", ""] + [f"- {n}" for n in self.notes]
        return "\n".join(lines) + "\n"

    def csv_text(self) -> str:
        fields = list(self.row_keys)
        for k in self.keys:
            fields += [k, f"{k}_ci_low", f"{k}_ci_high", f"{k}_n"]
        fields += self.extra_keys
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
        w.writeheader()
        for _, labels, cells, extra in self.rows:
            row: dict[str, object] = dict(zip(self.row_keys, labels, strict=True))
            for k, c in zip(self.keys, cells, strict=True):
                row.update(c.csv(k))
            row.update({k: extra.get(k, "") for k in self.extra_keys})
            w.writerow(row)
        return buf.getvalue()


# --------------------------------------------------------------------------------------------------
def _family(task: str) -> str:
    return TASKS[task].family if task in TASKS else task


def _complete(results: Results, task: str, size: int, variant: str, seeds: Sequence[int],
              notes: list[str]) -> dict[int, RunResult]:
    out: dict[int, RunResult] = {}
    for seed in seeds:
        r = results.get((task, size, variant, seed))
        if r is None or r.status == "missing":
            notes.append(f"{_family(task)} {size}×{size}: no run of {variant} for seed {seed}")
        elif not r.complete:
            budget = f"/{r.budget}" if r.budget else ""
            notes.append(f"{_family(task)} {size}×{size}: {variant} seed {seed} is {r.status} "
                         f"({len(r.fitness)}{budget} evaluations); left out")
        else:
            if r.status == "exhausted":
                notes.append(f"{_family(task)} {size}×{size}: {variant} seed {seed} stopped early "
                             f"(search exhausted after {len(r.fitness)} evaluations)")
            if r.failed:
                notes.append(f"{_family(task)} {size}×{size}: {variant} seed {seed}: {r.failed} of its "
                             f"{len(r.fitness)} evaluations failed (no fitness; see runs.csv and the run's errors)")
            if r.mostly_ga:
                assert r.ga_share is not None
                note = (f"{_family(task)} {size}×{size}: {variant} seed {seed}: {100 * r.ga_share:.0f}% of its Path A "
                        f"slots fell back to GA mutation; its cells ({MOSTLY_GA_FLAG}) measure mostly the GA, "
                        "not the agent")
                if note not in notes:
                    notes.append(note)
            elif r.flagged:
                ga = "no" if r.ga_share is None else f"{100 * r.ga_share:.1f}%"
                up = "" if r.upkeep_share is None else (
                    f", {100 * r.upkeep_share:.1f}% of its library-upkeep calls failed"
                    + (f" ({r.upkeep})" if r.upkeep else ""))
                note = (f"{_family(task)} {size}×{size}: {variant} seed {seed}: {ga} of its Path A slots fell back "
                        f"to GA mutation{up}; its cells ({FLAG}) are above the {100 * r.flag_share:.0f}% "
                        "fallback threshold")
                if note not in notes:
                    notes.append(note)
            out[seed] = r
    setups = _setups(out)
    if len(setups) > 1:
        note = (f"{_family(task)} {size}×{size}: {variant}: its seeds ran on different LLM setups, "
                f"{_per_seed(setups)}; its cells ({MIXED_LLM_FLAG}) mix them")
        if note not in notes:
            notes.append(note)
    return out


MOSTLY_GA_FLAG = "⚠ mostly GA"
FLAG = "⚠ fallback"
"""Cell flag of a run above the experiment's ``fallback_flag`` threshold (but not mostly GA)."""


MIXED_LLM_FLAG = "⚠ mixed LLM"
"""Cell flag of a cell whose seeds ran on different LLM backends, models, agent profiles or prompt sets."""


def _setups(runs: dict[int, RunResult]) -> dict[str, list[int]]:
    """Each LLM setup of ``runs`` in words -> the seeds that ran on it (runs without a backend left out)."""
    out: dict[str, list[int]] = {}
    for seed in sorted(runs):
        if runs[seed].llm:
            out.setdefault(runs[seed].llm, []).append(seed)
    return out


def _per_seed(setups: dict[str, list[int]]) -> str:
    """``A (seeds 0, 1); B (seed 2)``."""

    def seeds(s: list[int]) -> str:
        return ("seed " if len(s) == 1 else "seeds ") + ", ".join(map(str, s))

    return "; ".join(f"{text} ({seeds(s)})" for text, s in setups.items())


def llm_text(runs: dict[int, RunResult]) -> str:
    """What answered the LLM calls of a cell's runs: the one setup, ``mixed: A (seeds 0, 1); B (seed 2)``
    when its seeds differ, or "" when none of them has an LLM backend."""
    setups = _setups(runs)
    return next(iter(setups), "") if len(setups) <= 1 else "mixed: " + _per_seed(setups)


def _and(items: list[str]) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} and {items[-1]}"


def _best_cell(runs: dict[int, RunResult]) -> Cell:
    if not runs:
        return Cell()
    flag = (MOSTLY_GA_FLAG if any(r.mostly_ga for r in runs.values())
            else FLAG if any(r.flagged for r in runs.values()) else "")
    if len(_setups(runs)) > 1:
        flag = f"{flag} {MIXED_LLM_FLAG}".strip()
    return Cell(summarise([r.best for r in runs.values()]), flag=flag)


def confirm_header(spec: ExperimentSpec, results: Results) -> str | None:
    """The label of the confirmed-fitness columns (``confirmed, mean over 2 fresh PPO seeds``), None when the
    experiment asks no ``confirm`` and no run of it was confirmed (the table then has no such columns)."""
    labels = {r.confirmed.label() for r in results.values() if r.confirmed is not None and r.confirmed.bodies}
    if spec.confirm is not None:
        labels.add(confirm_label(spec.protocol, spec.confirm.seeds))
    return " / ".join(sorted(labels)) if labels else None


def _confirmed_cell(runs: dict[int, RunResult], where: str, notes: list[str]) -> Cell:
    """The confirmed fitness of the runs' reported best bodies, summarised over the seeds that have one;
    ``not confirmed`` when none has; a note names the seeds left out."""
    have = {seed: r.confirmed_fitness for seed, r in runs.items() if r.confirmed_fitness is not None}
    missing = sorted(set(runs) - set(have))
    if have and missing:
        notes.append(f"{where}: confirmed fitness over seeds {sorted(have)} only; seed(s) {missing} not confirmed")
    if not have:
        return Cell(empty=NOT_CONFIRMED if runs else "—")
    return Cell(summarise([v for v in have.values() if v is not None]))


def _confirm_caption(label: str) -> str:
    what = label.removeprefix("confirmed, ")
    return (f"Confirmed fitness ({what}): each run's reported best body evaluated again on fresh seeds the "
            "search never used (`autorobotist confirm`), averaged, then summarised over the table's seeds like the "
            "maximal fitness beside it, which is one evaluation per body and so biased upward.")


class _LLMColumns:
    """The LLM setups each column's cells ran on: one CSV text per cell, and the caption's sentence."""

    def __init__(self) -> None:
        self.used: dict[str, dict[str, list[str]]] = {}
        """Column header -> setup in words -> the rows (``Walker 5×5``) with a run on it."""
        self.mixed: set[str] = set()
        """Headers of the columns with a cell whose seeds ran on several setups."""

    def cell(self, header: str, where: str, runs: dict[int, RunResult]) -> str:
        """Note the setups of one cell's ``runs``; returns the cell's :func:`llm_text`."""
        setups = _setups(runs)
        for text in setups:
            rows = self.used.setdefault(header, {}).setdefault(text, [])
            if where not in rows:
                rows.append(where)
        if len(setups) > 1:
            self.mixed.add(header)
        return llm_text(runs)

    def caption(self) -> str:
        """``LLM backend of Auto-Robotist: offline heuristic — no language model.``: one sentence per
        setup shared by columns ("" when no column has an agent run); a column whose rows ran on several
        setups names the rows of each, and says which cells mix them."""
        said: dict[str, list[str]] = {}
        for header, setups in self.used.items():
            if len(setups) == 1:
                desc = md_cell(next(iter(setups)))
            else:
                desc = _and([f"{md_cell(text)} (in {', '.join(rows)})" for text, rows in setups.items()])
                if header in self.mixed:
                    desc += f"; its cells marked {MIXED_LLM_FLAG} mix seeds of several"
            said.setdefault(desc, []).append(md_cell(header))
        return " ".join(f"LLM backend of {_and(headers)}: {desc}." for desc, headers in said.items())


def _with_llm(caption: str, columns: _LLMColumns) -> str:
    """``caption`` followed by the columns' LLM sentence."""
    llm = columns.caption()
    return f"{caption} {llm}" if llm else caption


def _vs(a: dict[int, RunResult], g: dict[int, RunResult], where: str, notes: list[str]) -> tuple[Cell, Cell, Cell]:
    """Δ, S, L of A against G over the seeds both have."""
    seeds = sorted(set(a) & set(g))
    if not seeds:
        return Cell(signed=True), Cell(), Cell()
    cs = compare_seeds([(a[s].fitness, g[s].fitness) for s in seeds], mode="truncate")
    for key in ("delta", "S", "L"):
        for n in cs[key].notes:
            if n != "single seed":
                notes.append(f"{where}: {'Δ' if key == 'delta' else key}: {n}")
    return Cell(cs["delta"], signed=True), Cell(cs["S"]), Cell(cs["L"])


def _bold_max(cells: Sequence[Cell]) -> None:
    vals = [c.value for c in cells if c.value is not None]
    if len(vals) < 2:
        return
    top = round(max(vals), 2)
    for c in cells:
        if c.value is not None and round(c.value, 2) == top:
            c.bold = True


def protocol_label(protocol: str, params: dict[str, Any]) -> str:
    """What produced the table's numbers, in words: the protocol, its summary and any changed parameters."""
    from autorobotist.evaluation.protocols import make_protocol

    proto = make_protocol(protocol, dict(params))
    defaults = make_protocol(protocol).params()
    changed = [f"{k}={v}" for k, v in sorted(proto.params().items()) if defaults.get(k) != v]
    extra = f"; parameters changed from its defaults: {', '.join(changed)}" if changed else ""
    return f"protocol `{protocol}`: {proto.summary}{extra}"


def _ci_caption(spec: ExperimentSpec) -> str:
    n = len(spec.seeds)
    label = protocol_label(spec.protocol, spec.params)
    if n == 1:
        return f"One seed ({spec.seeds[0]}); {label}."
    return f"Mean ± half-width of the 95% Student-t confidence interval over {n} seeds {spec.seeds}; {label}."


def table1(spec: ExperimentSpec, results: Results) -> Table:
    """The paper's Table 1 from the runs of the ``ga`` and ``auto`` column variants; with a ``plus`` variant
    (e.g. the ``auto+`` profile beside the paper's agent) two more columns: its best fitness and its Δ against
    ``auto``."""
    ga, auto = spec.table.columns["ga"], spec.table.columns["auto"]
    plus = spec.table.columns.get("plus") or ""
    plus = plus if plus in {v.name for v in spec.variants} else ""
    plus_label = next((v.label or v.name for v in spec.variants if v.name == plus), plus)
    sizes = sorted({k[1] for k in results if k[2] in (ga, auto)}) or [5]
    t = Table("table1", f"{spec.name}: cold-start search (Table 1)",
              "Δ = Auto-Robotist − GA; S = convergence speedup of Auto-Robotist relative to GA, "
              "L = lead fraction over the budget. "
              + (f"Δ {plus_label} = {plus_label} − Auto-Robotist. " if plus else "") + _ci_caption(spec),
              ["Task"], ["task", "size"], ["GA", "Auto-Robotist", "Δ", "S", "L",
                                           *((plus_label, f"Δ {plus_label}") if plus else ())],
              ["ga", "auto_robotist", "delta", "S", "L", *(("plus", "plus_delta") if plus else ())],
              extra_keys=["auto_robotist_llm", *(["plus_llm"] if plus else [])])
    confirmed = confirm_header(spec, results)
    if confirmed:
        heads = [("GA", "ga"), ("Auto-Robotist", "auto_robotist"), *([(plus_label, "plus")] if plus else [])]
        t.headers += [f"{h} ({confirmed})" for h, _ in heads]
        t.keys += [f"{k}_confirmed" for _, k in heads]
        t.caption += " " + _confirm_caption(confirmed)
    llm = _LLMColumns()
    for size in sizes:
        for task in spec.tasks:
            where = f"{_family(task)} {size}×{size}"
            g = _complete(results, task, size, ga, spec.seeds, t.notes)
            a = _complete(results, task, size, auto, spec.seeds, t.notes)
            cg, ca = _best_cell(g), _best_cell(a)
            p = _complete(results, task, size, plus, spec.seeds, t.notes) if plus else {}
            cp = _best_cell(p)
            _bold_max([cg, ca, cp] if plus else [cg, ca])
            label = _family(task) if len(sizes) == 1 else f"{_family(task)} {size}×{size}"
            llm.cell("GA", where, g)
            extra = {"auto_robotist_llm": llm.cell("Auto-Robotist", where, a)}
            cells = [cg, ca, *_vs(a, g, where, t.notes)]
            if plus:
                extra["plus_llm"] = llm.cell(plus_label, where, p)
                cells += [cp, _vs(p, a, f"{where} ({plus_label})", t.notes)[0]]
            if confirmed:
                cells += [_confirmed_cell(runs, where, t.notes) for runs in ([g, a, p] if plus else [g, a])]
            t.rows.append(Row([label], [task, str(size)], cells, extra))
    t.caption = _with_llm(t.caption, llm)
    return t


def table2(spec: ExperimentSpec, results: Results) -> Table:
    """The paper's Table 2 (10×10) from the upsample, GA, w/o-ref and w/-ref column variants."""
    cols = spec.table.columns
    size = 10
    t = Table("table2", f"{spec.name}: cross-scale transfer at 10×10 (Table 2)",
              "Upsampling: the 5×5 elite tiled 2×2 and evaluated at 10×10. Full search: 10×10 runs. "
              "Δ = Auto-Robotist w/ ref − GA; S and L of Auto-Robotist w/ ref against GA. "
              + _ci_caption(spec),
              ["Task"], ["task"],
              ["Upsampling GA", "Upsampling Auto-Robotist", "Full search GA", "Auto-Robotist w/o ref",
               "Auto-Robotist w/ ref", "Δ", "S", "L"],
              ["upsample_ga", "upsample_auto_robotist", "ga", "auto_robotist_noref", "auto_robotist_ref",
               "delta", "S", "L"],
              extra_keys=["upsample_auto_robotist_llm", "auto_robotist_noref_llm", "auto_robotist_ref_llm"])
    names = {v.name for v in spec.variants}
    confirmed = confirm_header(spec, results)
    if confirmed:
        t.headers += [f"{h} ({confirmed})" for h in ("Full search GA", "Auto-Robotist w/o ref", "Auto-Robotist w/ ref")]
        t.keys += ["ga_confirmed", "auto_robotist_noref_confirmed", "auto_robotist_ref_confirmed"]
        t.caption += " " + _confirm_caption(confirmed)
    llm = _LLMColumns()
    for task in spec.tasks:
        where = f"{_family(task)} {size}×{size}"

        def runs(role: str, _task: str = task) -> dict[int, RunResult]:
            v = cols.get(role, "")
            return _complete(results, _task, size, v, spec.seeds, t.notes) if v in names else {}

        up_g, up_a, g, noref, ref = (runs(r) for r in ("up_ga", "up_auto", "ga", "noref", "ref"))
        full = [_best_cell(g), _best_cell(noref), _best_cell(ref)]
        _bold_max(full)
        texts = [llm.cell(h, where, r) for h, r in zip(t.headers[:5], (up_g, up_a, g, noref, ref), strict=True)]
        extra = dict(zip(t.extra_keys, (texts[1], texts[3], texts[4]), strict=True))
        cells = [_best_cell(up_g), _best_cell(up_a), *full, *_vs(ref, g, where, t.notes)]
        if confirmed:
            cells += [_confirmed_cell(runs, where, t.notes) for runs in (g, noref, ref)]
        t.rows.append(Row([_family(task)], [task], cells, extra))
    t.caption = _with_llm(t.caption, llm)
    missing = [role for role in ("up_ga", "up_auto", "ga", "noref", "ref") if cols.get(role, "") not in names]
    if missing:
        t.notes.append("columns without a variant in this experiment: "
                       + ", ".join(f"{r} ({cols.get(r)!r})" for r in missing))
    return t


def variants_table(spec: ExperimentSpec, results: Results) -> Table:
    """Best fitness of every search/upsample variant per task and size, with the change vs ``reference``."""
    ref = spec.table.columns.get("reference") or ""
    t = Table("variants", f"{spec.name}: best fitness per variant",
              (f"Change = (variant − {ref}) / |{ref}| of the mean best fitness. " if ref else "")
              + _ci_caption(spec),
              ["Task", "Variant"], ["task", "size", "variant"], ["Best fitness", "Change vs " + (ref or "—")],
              ["best_fitness", "change_pct"], extra_keys=["llm"])
    confirmed = confirm_header(spec, results)
    if confirmed:
        t.headers.append(f"Best fitness ({confirmed})")
        t.keys.append("best_fitness_confirmed")
        t.caption += " " + _confirm_caption(confirmed)
    llm = _LLMColumns()
    for task in spec.tasks:
        for size in sorted({s for v in spec.variants for s in spec.variant_sizes(v)}):
            base = _best_cell(_complete(results, task, size, ref, spec.seeds, [])) if ref else Cell()
            for v in spec.variants:
                if size not in spec.variant_sizes(v):
                    continue
                runs = _complete(results, task, size, v.name, spec.seeds, t.notes)
                cell = _best_cell(runs)
                change = Cell(signed=True, digits=1, suffix="%")
                if v.name != ref and cell.value is not None and base.value not in (None, 0.0):
                    assert base.value is not None
                    pct = 100.0 * (cell.value - base.value) / abs(base.value)
                    change = Cell(Summary(pct, pct, pct, 1, 0.0), signed=True, digits=1, suffix="%")
                label = f"{_family(task)} {size}×{size}"
                extra = {"llm": llm.cell(v.label or v.name, label, runs)}
                cells = [cell, change]
                if confirmed:
                    cells.append(_confirmed_cell(runs, f"{label} {v.label or v.name}", t.notes)
                                 if v.kind == "search" else Cell())
                t.rows.append(Row([label, v.label or v.name], [task, str(size), v.name], cells, extra))
    t.caption = _with_llm(t.caption, llm)
    return t


TABLE_BUILDERS = {"table1": table1, "table2": table2, "variants": variants_table}


def build_table(spec: ExperimentSpec, results: Results) -> Table | None:
    """The table the spec asks for (None for ``table: none``)."""
    builder = TABLE_BUILDERS.get(spec.table.kind)
    for r in results.values():
        r.flag_share = spec.fallback_flag
    return builder(spec, results) if builder else None


def write_table(table: Table, out_dir: str | Path) -> list[Path]:
    """Write ``<kind>.md`` and ``<kind>.csv`` into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for suffix, text in ((".md", table.markdown()), (".csv", table.csv_text())):
        p = out / f"{table.kind}{suffix}"
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(p)
        paths.append(p)
    return paths
