"""Progress in a log: one line per generation, no carriage-return frames (``run/observers.py``)."""

from __future__ import annotations

import io

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.run.config import RunConfig
from autorobotist.run.observers import ProgressObserver
from autorobotist.run.runner import start_run
from autorobotist.store import RunStore


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _cfg() -> RunConfig:
    p = make_protocol("debug", {})
    return RunConfig("Walker-v0", 5, "ga", 20, "debug", p.params(), 1, pop_size=5)


def test_a_run_logged_to_a_file_writes_one_line_per_generation(tmp_path, capsys):
    out = start_run(_cfg(), tmp_path / "r", executor=InlineExecutor(), progress=True)
    err = capsys.readouterr().err
    assert "\r" not in err
    lines = [x for x in err.splitlines() if ": generation " in x]
    with RunStore.open(tmp_path / "r") as store:
        generations = store.n_generations()
    assert len(lines) == generations > 1  # one per generation
    assert lines[-1] == (f"ga Walker-v0 5x5: generation {generations - 1}: best {out.best_fitness:.3f}, 20/20 "
                         f"evaluations, {lines[-1].rsplit(', ', 1)[1]}")
    assert lines[0].startswith("ga Walker-v0 5x5: generation 0: best ") and ", 5/20 evaluations, " in lines[0]
    assert all(x.endswith(" elapsed") for x in lines)


def test_a_terminal_gets_the_bar_and_no_generation_lines():
    term = _Terminal()
    obs = ProgressObserver(10, label="t", stream=term)
    assert not obs.lines
    obs.on_generation(0, None, [])  # type: ignore[arg-type]
    obs.on_finish(None, "budget")  # type: ignore[arg-type]
    assert "generation" not in term.getvalue() and "evals" in term.getvalue()
    quiet = io.StringIO()
    off = ProgressObserver(10, stream=quiet, enabled=False)
    off.on_generation(0, None, [])  # type: ignore[arg-type]
    off.on_finish(None, "budget")  # type: ignore[arg-type]
    assert quiet.getvalue() == ""
