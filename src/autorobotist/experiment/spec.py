"""The experiment configuration (YAML) and its validation; the schema is documented in docs/experiments.md.

An experiment is a grid of runs: tasks × sizes × variants × seeds.  A *variant* is either a search
(``method`` ga / auto with ``options``) or an ``upsample`` step that evaluates the 2×2-tiled elite of
a 5×5 source variant at 10×10.  Variants may depend on 5×5 runs of another variant of the same task
and seed (``import_library_from`` for cross-scale transfer, ``source`` for upsampling).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autorobotist.tasks.registry import SIZES, TASKS, get_task

TABLE_KINDS = ("table1", "table2", "variants", "none")
VARIANT_KINDS = ("search", "upsample")
SOURCE_SIZE = 5
"""Grid of the source runs of transfer and upsample variants (the paper's 5×5)."""
UPSAMPLE_SIZE = 10
"""Grid an upsample variant evaluates at (the paper's 10×10)."""

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
_TOP_KEYS = {"name", "description", "protocol", "params", "seeds", "budgets", "tasks", "sizes", "variants",
             "table", "pop_size", "source_experiment", "prompts", "on_llm_failure", "keep_policies",
             "cores_per_eval", "fallback_flag", "confirm", "rung_screen"}
_VARIANT_KEYS = {"name", "kind", "method", "options", "sizes", "source", "budget", "label"}
_TABLE_DEFAULTS: dict[str, dict[str, str]] = {
    "table1": {"ga": "ga", "auto": "auto", "plus": ""},
    "table2": {"up_ga": "up-ga", "up_auto": "up-auto", "ga": "ga", "noref": "auto-noref", "ref": "auto-ref"},
    "variants": {"reference": ""},
    "none": {},
}


MAX_RUNS = 10_000
"""Most runs (tasks × sizes × variants × seeds) one experiment may plan: ``seeds: 100000000`` took 4 GB in 10 s."""
MAX_SEED = 2**63 - 1
"""Largest seed (numpy's generators and the run store take 64-bit seeds; ``run --seed`` checks the same)."""


class ExperimentError(ValueError):
    """The experiment configuration is invalid, or its runs cannot be planned or run."""


@dataclass(frozen=True)
class VariantSpec:
    """One column of the grid."""

    name: str
    """Unique name, part of every run folder name (letters, digits, ``_ . + -``)."""
    kind: str = "search"
    """``search`` (a run of ``method``) or ``upsample`` (the upsampled elite of ``source``)."""
    method: str | None = None
    """Searcher of a search variant: ``ga`` or ``auto``."""
    options: dict[str, Any] = field(default_factory=dict)
    """RunConfig options (agent switches, ``llm``, ``reference``, GA settings) without the experiment keys."""
    import_library_from: str | None = None
    """Transfer: the auto variant whose 5×5 run of the same task and seed supplies the library."""
    source: str | None = None
    """Upsample: the variant whose 5×5 run of the same task and seed is upsampled."""
    sizes: tuple[int, ...] | None = None
    """Grid sizes of this variant (None = the experiment's ``sizes``; upsample: always 10)."""
    budget: int | None = None
    """Overrides the experiment's budgets for this variant."""
    label: str | None = None
    """Column / row label in tables (default: the name)."""

    @property
    def depends_on(self) -> str | None:
        """The variant whose 5×5 runs this one needs, if any."""
        return self.import_library_from if self.kind == "search" else self.source


@dataclass(frozen=True)
class TableSpec:
    """Which summary table to write and which variants fill its columns."""

    kind: str = "none"
    """``table1`` (5×5: GA, Auto-Robotist, Δ, S, L; with a ``plus`` variant, its best fitness and Δ against
    Auto-Robotist), ``table2`` (10×10 transfer), ``variants`` (best
    fitness per variant, change vs ``reference``), or ``none``."""
    columns: dict[str, str] = field(default_factory=dict)
    """Column role → variant name (defaults in :data:`_TABLE_DEFAULTS`)."""


@dataclass(frozen=True)
class ConfirmSpec:
    """The ``confirm`` key: each search run's ``top`` best distinct bodies on ``seeds`` fresh seeds."""

    top: int = 5
    """Distinct bodies per run (best first by stored fitness)."""
    seeds: int = 2
    """Fresh seeds per body (derived from the run seed: :func:`autorobotist.run.confirm.confirm_seeds`)."""

    @property
    def evaluations(self) -> int:
        """Confirm evaluations per run: ``top * seeds``."""
        return self.top * self.seeds


@dataclass
class ExperimentSpec:
    """A validated experiment configuration."""

    name: str
    protocol: str
    """Fitness protocol name."""
    params: dict[str, Any]
    """The protocol's full parameters (defaults filled in)."""
    seeds: list[int]
    tasks: list[str]
    """Canonical task names."""
    sizes: list[int]
    variants: list[VariantSpec]
    table: TableSpec
    budgets: Any = "paper"
    """Raw ``budgets`` value (see :meth:`budget`)."""
    pop_size: int = 25
    source_experiment: str | None = None
    """Another experiment folder to take finished 5×5 source runs from."""
    description: str = ""
    prompts: str | None = None
    """Folder of prompt templates for every auto variant that sets no ``prompts`` option of its own."""
    on_llm_failure: str | None = None
    """``degrade`` or ``stop`` for every auto run (overrides the variants' option; None: theirs)."""
    fallback_flag: float = 0.10
    """Tables and ``runs.csv`` flag an agent run whose Path A GA-fallback share or failed share of
    library-upkeep calls is above this share (a reporting option, not part of any run's configuration)."""
    keep_policies: str = "none"
    """Trained PPO controllers every run keeps in ``<run>/policies/<body hash>.npz``: ``none``, ``all`` or
    ``top-K`` (the K best bodies), as ``run --keep-policies``.  An output option: not part of any run's
    configuration, so changing it never makes a run folder "another configuration"."""
    cores_per_eval: int = 1
    """Cores one evaluation may use (1..256, the executors' bound): divides a body's wall time on the
    dry-run's critical path, not its core-hours.  An execution setting (fitness is the same on any
    number of cores), not part of any run's configuration."""
    confirm: ConfirmSpec | None = None
    """Re-evaluate each finished search run's best bodies on fresh seeds (``autorobotist confirm``), as the
    run finishes; None: no confirmation.  An output option, not part of any run's configuration."""
    rung_screen: dict[str, int] | None = None
    """``{steps: R, keep: k}``: every search run trains each body to R env steps and only the best k of each
    generation to the full budget (``run --rung-screen R:K``, :mod:`autorobotist.run.rung`); part of each
    run's configuration.  None (the default): no screen."""
    source_text: str = ""
    """The YAML text the spec was read from (copied into the experiment folder)."""

    # ----- reading ------------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path) -> ExperimentSpec:
        """Read and validate a YAML experiment file."""
        import yaml

        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise ExperimentError(f"{p}: not a UTF-8 text file (an experiment is a YAML file)") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ExperimentError(f"{p}: not valid YAML: {exc}") from exc
        if not isinstance(data, Mapping):
            raise ExperimentError(f"{p}: expected a mapping at the top level, got {type(data).__name__}")
        spec = cls.from_dict(dict(data), default_name=p.stem)
        spec.source_text = text
        return spec

    @classmethod
    def from_dict(cls, d: dict[str, Any], default_name: str = "experiment") -> ExperimentSpec:
        """Validate a parsed configuration; raises :class:`ExperimentError` naming the problem."""
        from autorobotist.evaluation.protocols import make_protocol

        unknown = sorted(set(d) - _TOP_KEYS)
        if unknown:
            raise ExperimentError(f"unknown experiment key(s) {unknown}; known: {sorted(_TOP_KEYS)}")
        name = str(d.get("name") or default_name)
        if not _NAME.match(name):
            raise ExperimentError(f"experiment name {name!r} may only hold letters, digits and _ . + -")

        proto = d.get("protocol", "open-loop")
        params = d.get("params") or {}
        if isinstance(proto, Mapping):
            params = {**dict(proto.get("params") or {}), **dict(params)}
            proto = proto.get("name")
        if not isinstance(proto, str) or not proto:
            raise ExperimentError(f"protocol must be a protocol name or {{name, params}}, got {proto!r}")
        if not isinstance(params, Mapping):
            raise ExperimentError(f"params must be a mapping, got {params!r}")
        try:
            protocol = make_protocol(proto, dict(params))
        except (TypeError, ValueError) as exc:
            raise ExperimentError(f"protocol {proto!r}: {exc}") from exc

        seeds = _seeds(d.get("seeds", 1))
        tasks = _tasks(d.get("tasks", "all"))
        sizes = _sizes(d.get("sizes", [5]), "sizes")
        pop_size = _positive_int(d.get("pop_size", 25), "pop_size")
        if pop_size < 2:
            raise ExperimentError(f"pop_size must be >= 2, got {pop_size}")

        raw_variants = d.get("variants")
        if not raw_variants:
            raise ExperimentError("an experiment needs at least one variant, e.g. variants: [{name: ga, method: ga}]")
        if not isinstance(raw_variants, list):
            raise ExperimentError(f"variants must be a list, got {type(raw_variants).__name__}")
        variants = [_variant(v, i) for i, v in enumerate(raw_variants)]
        names = [v.name for v in variants]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ExperimentError(f"variant names must be unique; repeated: {dup}")

        spec = cls(name, protocol.name, protocol.params(), seeds, tasks, sizes, variants,
                   _table(d.get("table", "none")), d.get("budgets", "paper"), pop_size,
                   str(d["source_experiment"]) if d.get("source_experiment") else None,
                   str(d.get("description") or ""))
        spec.prompts = str(d["prompts"]) if d.get("prompts") else None
        if spec.prompts:
            from autorobotist.skills.prompts import TemplateError, TemplateSet

            try:
                TemplateSet.from_dir(spec.prompts)
            except TemplateError as exc:
                raise ExperimentError(f"prompts: {exc}") from exc
        failure = d.get("on_llm_failure")
        if failure is not None and failure not in ("degrade", "stop"):
            raise ExperimentError(f"on_llm_failure must be 'degrade' or 'stop', got {failure!r}")
        spec.on_llm_failure = failure
        if d.get("fallback_flag") is not None:
            from autorobotist.run.summary import check_flag_share

            try:
                spec.fallback_flag = check_flag_share(d["fallback_flag"], "fallback_flag")
            except ValueError as exc:
                raise ExperimentError(str(exc)) from exc
        spec.keep_policies = _keep_policies(d.get("keep_policies"))
        spec.confirm = _confirm(d.get("confirm"))
        spec.cores_per_eval = _cores_per_eval(d.get("cores_per_eval", 1))
        spec.rung_screen = _rung_screen(d.get("rung_screen"), spec)
        n_runs = len(spec.tasks) * len(spec.seeds) * sum(len(spec.variant_sizes(v)) for v in spec.variants)
        if n_runs > MAX_RUNS:
            raise ExperimentError(f"the grid has {n_runs:,} runs ({len(spec.tasks)} tasks x {len(spec.seeds)} seeds x "
                                  f"{len(spec.variants)} variants and their sizes); an experiment may plan at most "
                                  f"{MAX_RUNS:,}: split it")
        spec._check_variants()
        for task in spec.tasks:  # resolve every budget once so errors surface before anything runs
            for v in spec.variants:
                if v.kind == "search":
                    for size in spec.variant_sizes(v):
                        spec.budget(task, size, v)
        spec._check_table()
        import yaml

        spec.source_text = yaml.safe_dump(d, sort_keys=False, allow_unicode=True)
        return spec

    # ----- queries ------------------------------------------------------------------------------
    def variant(self, name: str) -> VariantSpec:
        for v in self.variants:
            if v.name == name:
                return v
        raise ExperimentError(f"no variant named {name!r}; variants: {[v.name for v in self.variants]}")

    def variant_sizes(self, v: VariantSpec) -> list[int]:
        if v.kind == "upsample":
            return [UPSAMPLE_SIZE]
        return list(v.sizes) if v.sizes is not None else list(self.sizes)

    def budget(self, task: str, size: int, variant: VariantSpec | None = None) -> int:
        """Evaluations of the run of ``variant`` on ``task`` at ``size``.

        Resolution: the variant's ``budget``; else ``budgets`` as an int; else, with ``budgets`` a
        mapping, the task's entry (an int, or a mapping size → int), the size's entry, ``default``;
        else the paper's budget (``TASKS``), multiplied by ``budgets.scale`` if given (rounded up).
        """
        if variant is not None and variant.budget is not None:
            return variant.budget
        b = self.budgets
        if b is None or b == "paper":
            return TASKS[task].budget(size)
        if isinstance(b, bool):
            raise ExperimentError(f"budgets must be 'paper', an int or a mapping, got {b!r}")
        if isinstance(b, int):
            return _positive_int(b, "budgets")
        if not isinstance(b, Mapping):
            raise ExperimentError(f"budgets must be 'paper', an int or a mapping, got {b!r}")
        allowed = {"default", "scale", *SIZES, *(str(s) for s in SIZES)}
        entries: dict[str, Any] = {}
        for k, v in b.items():
            if k in allowed:
                continue
            try:
                entries[get_task(str(k)).name] = v
            except KeyError as exc:
                raise ExperimentError(f"budgets: {k!r} is neither a task, a size ({list(SIZES)}), "
                                      "'default' nor 'scale'") from exc
        value: Any = None
        if task in entries:
            value = entries[task]
            if isinstance(value, Mapping):
                value = value.get(size, value.get(str(size)))
        if value is None:
            value = b.get(size, b.get(str(size)))
        if value is None:
            value = b.get("default")
        if value is None or value == "paper":
            scale = b.get("scale", 1.0)
            if isinstance(scale, bool) or not isinstance(scale, (int, float)) or scale <= 0:
                raise ExperimentError(f"budgets.scale must be a positive number, got {scale!r}")
            return max(1, math.ceil(TASKS[task].budget(size) * float(scale) - 1e-9))
        return _positive_int(value, f"budgets for {task} {size}x{size}")

    def run_key(self, task: str, size: int, variant: str, seed: int) -> str:
        """Folder name of one run: ``<task>-<n>x<n>-<variant>-s<seed>``."""
        return f"{task}-{size}x{size}-{variant}-s{seed}"

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration (JSON-able)."""
        d = dataclasses.asdict(self)
        d.pop("source_text", None)
        if d["rung_screen"] is None:  # off: the resolved configuration reads as it did without the key
            del d["rung_screen"]
        return d

    # ----- validation ---------------------------------------------------------------------------
    def _check_variants(self) -> None:
        from autorobotist.run.searchers import SEARCHERS
        by_name = {v.name: v for v in self.variants}
        for v in self.variants:
            if v.kind == "search":
                if v.method not in SEARCHERS:
                    raise ExperimentError(f"variant {v.name!r}: unknown method {v.method!r}; "
                                          f"known: {sorted(SEARCHERS)}")
                _check_options(v, self.variant_sizes(v), self.pop_size)
            dep = v.depends_on
            if dep is None:
                continue
            what = "import_library_from" if v.kind == "search" else "source"
            if dep not in by_name:
                raise ExperimentError(f"variant {v.name!r}: {what} {dep!r} is not a variant of this experiment")
            src = by_name[dep]
            if src.kind != "search":
                raise ExperimentError(f"variant {v.name!r}: {what} {dep!r} must be a search variant")
            if dep == v.name:
                raise ExperimentError(f"variant {v.name!r} cannot depend on itself")
            if SOURCE_SIZE not in self.variant_sizes(src):
                raise ExperimentError(f"variant {v.name!r}: {what} {dep!r} has no {SOURCE_SIZE}x{SOURCE_SIZE} runs "
                                      f"(add {SOURCE_SIZE} to its sizes)")
            if v.kind == "search" and src.method != "auto":
                raise ExperimentError(f"variant {v.name!r}: import_library_from {dep!r} must be an auto variant "
                                      f"(a {src.method} run has no skill library)")

    def _check_table(self) -> None:
        names = {v.name for v in self.variants}
        t = self.table
        if t.kind == "variants":
            ref = t.columns.get("reference") or ""
            if ref and ref not in names:
                raise ExperimentError(f"table.reference {ref!r} is not a variant of this experiment")
            return
        for role, vname in t.columns.items():
            if vname and vname not in names and role in _TABLE_DEFAULTS.get(t.kind, {}):
                explicit = vname != _TABLE_DEFAULTS[t.kind].get(role)
                if explicit:
                    raise ExperimentError(f"table.{role} {vname!r} is not a variant of this experiment")


# --------------------------------------------------------------------------------------------------
def _positive_int(x: Any, what: str) -> int:
    if isinstance(x, bool) or not isinstance(x, int) or x < 1:
        raise ExperimentError(f"{what} must be a positive integer, got {x!r}")
    return int(x)


def _confirm(x: Any) -> ConfirmSpec | None:
    """The ``confirm`` value: absent / null / false → None; true → the defaults; ``{top: K, seeds: S}``."""
    from autorobotist.run.confirm import DEFAULT_SEEDS, DEFAULT_TOP

    if x is None or x is False:
        return None
    if x is True:
        return ConfirmSpec(DEFAULT_TOP, DEFAULT_SEEDS)
    if not isinstance(x, Mapping):
        raise ExperimentError(f"confirm must be a mapping {{top: K, seeds: S}} (or true for top {DEFAULT_TOP}, "
                              f"{DEFAULT_SEEDS} seeds), got {x!r}")
    unknown = sorted(set(x) - {"top", "seeds"})
    if unknown:
        raise ExperimentError(f"unknown confirm key(s) {unknown}; known: ['seeds', 'top']")
    out = []
    for key, default in (("top", DEFAULT_TOP), ("seeds", DEFAULT_SEEDS)):
        v = x.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ExperimentError(f"confirm {key} must be an integer >= 1, got {v!r}")
        out.append(v)
    return ConfirmSpec(out[0], out[1])


def _cores_per_eval(x: Any) -> int:
    """The ``cores_per_eval`` value: an integer 1..``MAX_CORES_PER_EVAL`` (the executors' bound; not a bool,
    not 2.5)."""
    from autorobotist.evaluation.engine import MAX_CORES_PER_EVAL

    if isinstance(x, bool) or not isinstance(x, int) or not 1 <= x <= MAX_CORES_PER_EVAL:
        raise ExperimentError(f"cores_per_eval must be an integer 1..{MAX_CORES_PER_EVAL}, got {x!r}")
    return x


def _rung_screen(x: Any, spec: ExperimentSpec) -> dict[str, int] | None:
    """The ``rung_screen`` value, checked against the experiment's protocol and population (None: off)."""
    from autorobotist.run.rung import check_rung_screen

    try:
        screen = check_rung_screen(x, spec.protocol, spec.params, spec.pop_size)
    except ValueError as exc:
        raise ExperimentError(str(exc)) from exc
    return None if screen is None else screen.to_dict()


def _keep_policies(x: Any) -> str:
    """The ``keep_policies`` value, normalised (``Top-3`` → ``top-3``; absent → ``none``)."""
    from autorobotist.run.observers import normalise_keep_policies

    if x is None:
        return "none"
    try:
        return normalise_keep_policies(x, "keep_policies")
    except ValueError as exc:
        raise ExperimentError(str(exc)) from None


def _seeds(x: Any) -> list[int]:
    if isinstance(x, int) and not isinstance(x, bool):
        if x < 1:
            raise ExperimentError(f"seeds: a count must be >= 1, got {x}")
        if x > MAX_RUNS:
            raise ExperimentError(f"seeds: a count of {_count(x)} is more runs than an experiment may plan "
                                  f"(at most {MAX_RUNS:,} runs)")
        return list(range(x))
    if isinstance(x, list) and x and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in x):
        if len(x) > MAX_RUNS:
            raise ExperimentError(f"seeds: {len(x):,} seeds is more runs than an experiment may plan "
                                  f"(at most {MAX_RUNS:,} runs)")
        big = [s for s in x if s > MAX_SEED]
        if big:
            raise ExperimentError(f"seeds must be in 0..2^63-1 (as run --seed), got {_count(big[0])}")
        if len(set(x)) != len(x):
            raise ExperimentError(f"seeds must be distinct, got {x}")
        return [int(s) for s in x]
    try:
        shown = repr(x)[:200]
    except ValueError:  # an integer of over 4,300 digits
        shown = f"a {type(x).__name__} holding a huge number"
    raise ExperimentError(f"seeds must be a count (e.g. 3) or a list of non-negative integers, got {shown}")


def _count(n: int) -> str:
    """``n`` for an error line (a 5,000-digit number is described, not printed)."""
    return f"{n:,}" if n.bit_length() <= 128 else f"an integer of {n.bit_length()} bits"


def _tasks(x: Any) -> list[str]:
    if x == "all" or x is None:
        return list(TASKS)
    if isinstance(x, str):
        x = [x]
    if not isinstance(x, list) or not x:
        raise ExperimentError(f"tasks must be 'all' or a list of task names, got {x!r}")
    out = []
    for t in x:
        try:
            name = get_task(str(t)).name
        except KeyError as exc:
            raise ExperimentError(str(exc.args[0]) if exc.args else str(exc)) from exc
        if name not in out:
            out.append(name)
    return out


def _sizes(x: Any, what: str) -> list[int]:
    if isinstance(x, int) and not isinstance(x, bool):
        x = [x]
    if not isinstance(x, list) or not x or any(s not in SIZES for s in x):
        raise ExperimentError(f"{what} must be a list of grid sizes from {list(SIZES)}, got {x!r}")
    return sorted({int(s) for s in x})


def _variant(v: Any, i: int) -> VariantSpec:
    if not isinstance(v, Mapping):
        raise ExperimentError(f"variants[{i}] must be a mapping like {{name: ga, method: ga}}, got {v!r}")
    unknown = sorted(set(v) - _VARIANT_KEYS)
    if unknown:
        raise ExperimentError(f"variants[{i}]: unknown key(s) {unknown}; known: {sorted(_VARIANT_KEYS)}")
    name = v.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise ExperimentError(f"variants[{i}]: name {name!r} is required and may only hold letters, digits, _ . + -")
    kind = v.get("kind", "search")
    if kind not in VARIANT_KINDS:
        raise ExperimentError(f"variant {name!r}: kind must be one of {list(VARIANT_KINDS)}, got {kind!r}")
    options = v.get("options") or {}
    if not isinstance(options, Mapping):
        raise ExperimentError(f"variant {name!r}: options must be a mapping, got {options!r}")
    options = dict(options)
    budget = v.get("budget")
    if budget is not None:
        budget = _positive_int(budget, f"variant {name!r}: budget")
    sizes = _sizes(v["sizes"], f"variant {name!r}: sizes") if v.get("sizes") is not None else None
    label = str(v["label"]) if v.get("label") else None
    if kind == "upsample":
        source = v.get("source")
        if not isinstance(source, str):
            raise ExperimentError(f"upsample variant {name!r} needs source: <variant name>")
        extra = sorted(k for k in ("method", "options", "budget") if v.get(k))
        if extra:
            raise ExperimentError(f"upsample variant {name!r}: {extra} do not apply (it upsamples {source!r})")
        if sizes is not None and sizes != [UPSAMPLE_SIZE]:
            raise ExperimentError(f"upsample variant {name!r} always evaluates at {UPSAMPLE_SIZE}x{UPSAMPLE_SIZE}")
        return VariantSpec(name, "upsample", None, {}, None, source, None, None, label)
    method = v.get("method")
    if not isinstance(method, str):
        raise ExperimentError(f"variant {name!r} needs method: ga or auto")
    imp = options.pop("import_library_from", None)
    if imp is not None and not isinstance(imp, str):
        raise ExperimentError(f"variant {name!r}: import_library_from must be a variant name, got {imp!r}")
    if "import_library" in options:
        raise ExperimentError(f"variant {name!r}: use import_library_from: <variant> (the experiment finds the "
                              "source run of the same task and seed)")
    return VariantSpec(name, "search", method, options, imp, None, tuple(sizes) if sizes else None, budget, label)


def _check_options(v: VariantSpec, sizes: list[int], pop_size: int) -> None:
    """Reject option names the method does not know (a typo would otherwise be ignored silently), and
    values of the wrong type or out of range (``temperature: hot``, ``mutation_rate: 5.0``)."""
    from autorobotist.run.searchers import OPTIONS

    if v.method == "ga" and v.import_library_from:
        raise ExperimentError(f"variant {v.name!r}: import_library_from applies to auto variants only")
    known = OPTIONS[v.method]
    if "llm_options" in v.options:
        from autorobotist.llm.openai_backend import check_options

        if not isinstance(v.options["llm_options"], Mapping):
            raise ExperimentError(f"variant {v.name!r}: llm_options must be a mapping of openai backend "
                                  f"settings, got {v.options['llm_options']!r}")
        try:
            check_options(v.options["llm_options"])
        except ValueError as exc:
            raise ExperimentError(f"variant {v.name!r}: {exc}") from exc
    unknown = sorted(set(v.options) - known)
    if unknown:
        raise ExperimentError(f"variant {v.name!r}: unknown {v.method} option(s) {unknown}; known: {sorted(known)}")
    from autorobotist.run.searchers import check_options as check_values

    for size in sizes:
        try:  # types and ranges, from the searchers' one declaration (as `run` checks them)
            check_values(v.method, v.options, size, pop_size)
        except ValueError as exc:
            raise ExperimentError(f"variant {v.name!r}: {exc}") from None


def _table(x: Any) -> TableSpec:
    if x is None:
        x = "none"
    if isinstance(x, str):
        x = {"kind": x}
    if not isinstance(x, Mapping):
        raise ExperimentError(f"table must be one of {list(TABLE_KINDS)} or a mapping {{kind: ..., <role>: <variant>}}")
    kind = x.get("kind", "none")
    if kind not in TABLE_KINDS:
        raise ExperimentError(f"table kind must be one of {list(TABLE_KINDS)}, got {kind!r}")
    defaults = _TABLE_DEFAULTS[kind]
    roles = {k: str(v) for k, v in x.items() if k != "kind"}
    unknown = sorted(set(roles) - set(defaults))
    if unknown:
        raise ExperimentError(f"table {kind}: unknown column role(s) {unknown}; known: {sorted(defaults)}")
    return TableSpec(kind, {**defaults, **roles})
