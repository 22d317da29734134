"""The layering rules of ``docs/ARCHITECTURE.md``, checked over the source's import graph.

The graph is built from the AST of every module under ``src/autorobotist`` (nothing is imported):
an edge ``a -> b`` for every ``import b`` / ``from b import x`` in ``a``, at module level or inside a
function, ``from pkg import mod`` pointing at the module ``pkg.mod``.  Importing ``pkg.mod`` also runs
``pkg/__init__.py``, but that implicit step is not an edge: a package ``__init__`` that lists its
modules (a registry table, pyribs style) is the module above them, not a cycle with them.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "autorobotist"
PKG = "autorobotist"

# search: the pure ask/tell searchers; they may use the bodies, the skill library and the LLM contract
# (llm/base.py, and sanitize.py — also importable as llm/sanitize.py —: text clipping and scrubbing, which
# imports nothing of the project)
SEARCH_MAY_IMPORT = ("design", "skills", "llm.base", "llm.sanitize", "sanitize", "search")
# design sits at the bottom: nothing of the project above it
DESIGN_MAY_IMPORT = ("design",)


def module_names(src: Path = SRC) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` under ``src`` (a package is its ``__init__``)."""
    out = {}
    for p in sorted(src.rglob("*.py")):
        parts = list(p.relative_to(src.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def import_graph(src: Path = SRC) -> dict[str, set[str]]:
    """Module -> the project modules it imports (module-level and function-level imports alike)."""
    mods = module_names(src)
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, base] if base else up)
                for a in node.names:
                    sub = f"{base}.{a.name}"
                    targets.add(sub if sub in mods else base)
        graph[name] = {t for t in targets if t in mods and t != name}
    return graph


def dynamic_imports(src: Path = SRC) -> list[str]:
    """``file:line`` of every ``__import__`` / ``import_module`` call naming a project module: such
    imports hide edges from the graph (list the modules in a table instead)."""
    out = []
    for path in module_names(src).values():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not (isinstance(node, ast.Call) and node.args):
                continue
            fn = node.func.id if isinstance(node.func, ast.Name) else getattr(node.func, "attr", "")
            if fn in ("__import__", "import_module") and PKG in ast.unparse(node.args[0]):
                out.append(f"{path.relative_to(src.parent)}:{node.lineno}")
    return sorted(out)


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def _inside(module: str, folders: tuple[str, ...]) -> bool:
    return any(module == f"{PKG}.{f}" or module.startswith(f"{PKG}.{f}.") for f in folders)


def violations(graph: dict[str, set[str]], folder: str, allowed: tuple[str, ...]) -> list[str]:
    """``a -> b`` for every import from ``folder`` of a project module outside ``allowed``."""
    return sorted(f"{a} -> {b}" for a, targets in graph.items() if _inside(a, (folder,))
                  for b in targets if b != PKG and not _inside(b, allowed))


@pytest.fixture(scope="module")
def graph():
    return import_graph()


def test_no_import_cycles(graph):
    found = cycles(graph)
    assert not found, "import cycles:\n" + "\n".join("  " + " <-> ".join(c) for c in found)


def test_no_dynamic_imports_of_project_modules():
    found = dynamic_imports()
    assert not found, "dynamic imports of project modules: " + ", ".join(found)


def test_search_imports_only_design_skills_and_the_llm_contract(graph):
    bad = violations(graph, "search", SEARCH_MAY_IMPORT)
    assert not bad, "search/ imports beyond design, skills and the LLM contract:\n" + "\n".join("  " + b for b in bad)


def test_design_imports_nothing_above_it(graph):
    bad = violations(graph, "design", DESIGN_MAY_IMPORT)
    assert not bad, "design/ imports modules above it:\n" + "\n".join("  " + b for b in bad)


def test_the_checks_catch_a_wrong_import(tmp_path):
    """The graph sees function-level and relative imports, and a cycle through them."""
    pkg = tmp_path / PKG
    for folder in ("design", "search", "evaluation"):
        (pkg / folder).mkdir(parents=True)
        (pkg / folder / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "design" / "body.py").write_text("def f():\n    from ..evaluation import engine\n")
    (pkg / "evaluation" / "engine.py").write_text("from autorobotist.design.body import f\n")
    (pkg / "search" / "ga.py").write_text("import autorobotist.evaluation.engine\n")
    (pkg / "search" / "auto.py").write_text("def g():\n    __import__(f'autorobotist.{1}')\n")
    g = import_graph(pkg)
    assert violations(g, "design", DESIGN_MAY_IMPORT) == [f"{PKG}.design.body -> {PKG}.evaluation.engine"]
    assert violations(g, "search", SEARCH_MAY_IMPORT) == [f"{PKG}.search.ga -> {PKG}.evaluation.engine"]
    assert cycles(g) == [[f"{PKG}.design.body", f"{PKG}.evaluation.engine"]]
    assert dynamic_imports(pkg) == [f"{PKG}/search/auto.py:2"]


LARGE_FILE_LINES = 650
"""Files above this many lines must be listed in :data:`LARGE_FILES` with the one role they hold."""
LARGE_FILES = {
    "skills/parse.py": "parsing and validating LLM answers of every operation (issue 13: one role, kept whole)",
    "skills/library.py": "the skill library's operations (Add, Diagnose, Merge, re-attribution, retrieval, I/O)",
    "llm/offline.py": "the offline heuristic backend's operations (descriptors and vocabulary are their own files)",
    "evaluation/protocols/ppo.py": "the `paper` / `ppo-short` PPO, top to bottom in one module (CleanRL style)",
    "skills/prompts.py": "prompt templates: the shipped and --prompts sets, their checks and bounds, rendering",
    "search/auto.py": "the Auto-Robotist agent's ask/tell: Path A/B proposals and the library upkeep after evaluation",
    "llm/openai_backend.py": "one chat-completions call end to end: attempts, retries, adaptations, circuit, budget",
}


def test_large_files_hold_one_named_role():
    """No file grows past the limit unnoticed: each large one is listed with its single role, and the list is exact."""
    sizes = {str(p.relative_to(SRC)): len(p.read_text().splitlines()) for p in SRC.rglob("*.py")}
    large = {name for name, n in sizes.items() if n > LARGE_FILE_LINES}
    unlisted = large - set(LARGE_FILES)
    assert not unlisted, f"files over {LARGE_FILE_LINES} lines without a stated role: {unlisted}"
    assert set(LARGE_FILES) <= set(sizes), f"listed files that do not exist: {set(LARGE_FILES) - set(sizes)}"
