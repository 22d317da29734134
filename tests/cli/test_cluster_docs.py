"""The commands of docs/cluster.md run as written: every ``autorobotist`` line in its shell blocks.

``experiment`` lines are run twice in-process: with ``--dry-run`` added (the plan and the estimate,
no cluster), and as written up to the executor (``run_experiment`` replaced by a recorder), so the
``--yes`` gate, the flags and the paths are those a user gets.  ``/data`` is a temporary folder.
"""

import re
import shlex
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml

from autorobotist.cli.main import build_parser, main

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "cluster.md"


def documented_commands() -> list[list[str]]:
    """The argument lists of every ``.../autorobotist ...`` command in the doc's ```bash blocks."""
    blocks = re.findall(r"```bash\n(.*?)```", DOC.read_text(), flags=re.S)
    out = []
    for block in blocks:
        for line in block.splitlines():
            line = line.split(" #")[0].strip()
            if "autorobotist " not in line or line.startswith("bash "):
                continue
            tokens = shlex.split(line)
            idx = next(i for i, t in enumerate(tokens) if t.endswith("/autorobotist") or t == "autorobotist")
            out.append(tokens[idx + 1:])
    return out


def test_the_doc_has_the_recipe():
    cmds = documented_commands()
    experiments = [c for c in cmds if c[0] == "experiment"]
    assert len(experiments) >= 4 and any(c[0] == "doctor" for c in cmds)
    text = DOC.read_text()
    for needle in ("scripts/cluster_wheels.sh", ".cache/wheels/cluster", "ray job submit", "--yes",
                   "AUTOROBOTIST_CACHE", "persistent storage", "scripts/ray-cluster.yaml"):
        assert needle in text, needle
    assert (ROOT / "scripts" / "cluster_wheels.sh").exists()
    cluster = yaml.safe_load((ROOT / "scripts" / "ray-cluster.yaml").read_text())
    assert cluster["available_node_types"]["head"]["resources"] == {"CPU": 0}
    assert any("/opt/wheels/*.whl" in c for c in cluster["setup_commands"])


@pytest.mark.parametrize("args", documented_commands(), ids=lambda a: " ".join(a)[:60])
def test_documented_command_runs_as_written(args, tmp_path, monkeypatch, capsys):
    args = [a.replace("/data", str(tmp_path)) for a in args]
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    build_parser().parse_args(args)  # every flag exists
    if args[0] != "experiment":
        return
    dry = args if "--dry-run" in args else [*args, "--dry-run"]
    assert main(dry) == 0, capsys.readouterr().err
    assert "estimated cost" in capsys.readouterr().out
    if "--dry-run" in args:
        return
    calls = []

    def recorder(spec, out, **kwargs):
        calls.append((spec.name, Path(out), kwargs))
        return SimpleNamespace(table=None, utilisation=None, written=[], outcomes={}, ok=True, final=[])

    import autorobotist.experiment

    monkeypatch.setattr(autorobotist.experiment, "run_experiment", recorder)
    assert main(args) == 0, capsys.readouterr().err  # the --yes gate passes: the command is complete
    ((_name, out, kwargs),) = calls
    assert out.is_absolute() and str(out).startswith(str(tmp_path))  # absolute --out, as ray job submit needs
    assert kwargs["executor"] == "ray"


def test_ray_runtime_env_reaches_the_executor(tmp_path, monkeypatch):
    calls = []

    def recorder(spec, out, **kwargs):
        calls.append(kwargs)
        return SimpleNamespace(table=None, utilisation=None, written=[], outcomes={}, ok=True, final=[])

    import autorobotist.experiment

    monkeypatch.setattr(autorobotist.experiment, "run_experiment", recorder)
    base = ["experiment", "quick-table1", "--out", str(tmp_path / "q"), "--executor", "ray"]
    assert main([*base, "--ray-runtime-env", '{"env_vars": {"A": "1"}}']) == 0
    assert calls[-1]["executor_options"] == {"runtime_env": {"env_vars": {"A": "1"}}}
    assert main([*base, "--ray-runtime-env", "[1]"]) == 2
    assert main([*base, "--ray-runtime-env", "{bad"]) == 2
    assert main(["experiment", "quick-table1", "--ray-runtime-env", "{}", "--out", str(tmp_path / "p")]) == 2
