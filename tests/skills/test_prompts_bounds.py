"""``--prompts`` templates are bounded at load (issue 21, Medium 3 and the Lows on template files).

``{parent_fitness:>100000000}`` passed the start-up check and made every prompt 100 MB (478 MB for a
50-evaluation offline run); ``>9000000000`` was a MemoryError; a 10 MB template made a 53 MB run
folder; a FIFO named ``propose.txt`` hung start-up; a binary file's error named no file.
"""

from __future__ import annotations

import os

import pytest

from autorobotist.cli.main import main
from autorobotist.skills.prompts import (
    MAX_PLACEHOLDER_USES,
    MAX_TEMPLATE_BYTES,
    TemplateError,
    TemplateSet,
    load_template,
)

PROPOSE = load_template("propose")


@pytest.mark.parametrize("text, why", [
    (PROPOSE.replace("{parent_fitness}", "{parent_fitness:>100000000}"), "width or precision >"),
    (PROPOSE.replace("{parent_fitness}", "{parent_fitness:>9000000000}"), "width or precision >"),
    (PROPOSE.replace("{parent_fitness}", "{parent_fitness:.99999f}"), "width or precision >"),
    (PROPOSE.replace("{parent_fitness}", "{parent_fitness:065}"), "width or precision >"),
    (PROPOSE + "x" * MAX_TEMPLATE_BYTES, "too large"),
    (PROPOSE + "{parent_body}" * (MAX_PLACEHOLDER_USES + 1), "more than"),
])
def test_oversized_templates_are_refused_at_load(tmp_path, text, why) -> None:
    (tmp_path / "propose.txt").write_text(text)
    with pytest.raises(TemplateError, match=why) as info:
        TemplateSet.from_dir(tmp_path)
    assert "propose" in str(info.value) and len(str(info.value)) < 500


def test_reasonable_format_specs_still_load(tmp_path) -> None:
    (tmp_path / "propose.txt").write_text(PROPOSE.replace("{parent_fitness}", "{parent_fitness:>12.4f}"))
    assert TemplateSet.from_dir(tmp_path).overridden == ["propose"]


@pytest.mark.parametrize("kind", ["fifo", "binary", "folder"])
def test_odd_template_files_are_named(tmp_path, kind) -> None:
    path = tmp_path / "propose.txt"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "binary":
        path.write_bytes(bytes(range(256)))
    else:
        path.mkdir()
    with pytest.raises(TemplateError) as info:
        TemplateSet.from_dir(tmp_path)
    assert str(path) in str(info.value)


def test_run_with_a_huge_width_exits_2_before_creating_the_run(tmp_path, capsys) -> None:
    prompts = tmp_path / "prompts"
    prompts.mkdir()
    (prompts / "propose.txt").write_text(PROPOSE.replace("{parent_fitness}", "{parent_fitness:>100000000}"))
    code = main(["run", "--task", "walker", "--budget", "50", "--method", "auto", "--llm", "offline",
                 "--protocol", "debug", "--executor", "inline", "--quiet", "--no-cache", "--prompts", str(prompts),
                 "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "width or precision >" in err
    assert not (tmp_path / "r").exists()
