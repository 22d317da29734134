"""Experiment suites: a grid of (task × size × variant × seed) runs under one folder, with tables.

``autorobotist experiment CONFIG.yaml`` (:mod:`autorobotist.cli.commands_experiment`) reads an
:class:`ExperimentSpec` (``spec.py``), plans the grid (:func:`plan_experiment`, ``plan.py``), runs
what is unfinished with several runs in flight on shared workers (:func:`run_experiment`,
``runner.py``, ``scheduler.py``) and writes ``runs.csv`` and the paper's tables (``results.py``,
``tables.py``).  See ``docs/experiments.md`` for the YAML schema.
"""

from pathlib import Path

from autorobotist.experiment.plan import PlannedRun, describe_plan, estimate, plan_experiment
from autorobotist.experiment.results import collect_results, write_summary
from autorobotist.experiment.runner import ExperimentOutcome, run_experiment
from autorobotist.experiment.spec import ExperimentError, ExperimentSpec, TableSpec, VariantSpec
from autorobotist.experiment.tables import RunResult, Table, build_table, table1, table2, variants_table

__all__ = [
    "ExperimentError",
    "ExperimentOutcome",
    "ExperimentSpec",
    "PlannedRun",
    "RunResult",
    "Table",
    "TableSpec",
    "VariantSpec",
    "build_table",
    "collect_results",
    "describe_plan",
    "estimate",
    "find_config",
    "plan_experiment",
    "run_experiment",
    "table1",
    "table2",
    "variants_table",
    "write_summary",
]


def find_config(name: str) -> Path:
    """``name`` as a file if it exists, else a shipped config (``src/autorobotist/configs/``) of that name.

    ``paper-table1`` and ``paper-table1.yaml`` both find the shipped ``paper-table1.yaml``.
    Raises :class:`FileNotFoundError` listing the shipped configs otherwise.
    """
    from importlib.resources import files

    p = Path(name)
    if p.is_file():
        return p
    shipped = files("autorobotist") / "configs"
    if p.name == name:  # a bare name, no folder part
        for cand in (name, f"{name}.yaml"):
            res = shipped / cand
            if res.is_file():
                return Path(str(res))
    known = sorted(r.name for r in shipped.iterdir() if r.name.endswith(".yaml")) if shipped.is_dir() else []
    raise FileNotFoundError(f"no experiment config {name!r} here, and no shipped config of that name; "
                            f"shipped: {', '.join(known) or 'none'}")
