"""`autorobotist report` and `autorobotist rollout` through the real command line entry point."""

from __future__ import annotations

from pathlib import Path

import pytest
from PIL import Image

from autorobotist.cli.main import main


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("runs")
    common = ["--task", "Walker-v0", "--budget", "50", "--protocol", "debug", "--executor", "inline", "--quiet"]
    assert main(["run", *common, "--method", "auto", "--llm", "offline", "--out", str(root / "auto")]) == 0
    assert main(["run", *common, "--method", "ga", "--out", str(root / "ga")]) == 0
    return root


def test_report_of_one_run_default_output(runs: Path, capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    assert main(["report", str(runs / "auto")]) == 0
    index = runs / "auto" / "report" / "index.html"
    assert capsys.readouterr().out.strip().splitlines()[-1] == str(index)
    assert index.is_file() and "Skill library" in index.read_text()


def test_report_of_folder_with_baseline(runs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    out = tmp_path / "r"
    assert main(["report", str(runs), "-o", str(out), "--baseline", str(runs / "ga")]) == 0
    assert capsys.readouterr().out.strip() == str(out / "index.html")
    text = (out / "index.html").read_text()
    assert "auto" in text and "baseline G" in text


def test_report_errors(runs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["report", str(tmp_path)]) == 2
    assert "no runs under" in capsys.readouterr().err
    assert main(["report", str(runs / "auto"), "--baseline", str(runs)]) == 2
    assert "one run folder" in capsys.readouterr().err


def test_rollout_command(runs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gif = tmp_path / "best.gif"
    capsys.readouterr()
    assert main(["rollout", str(runs / "ga"), "--rank", "2", "-o", str(gif), "--steps", "20", "--fps", "10",
                 "--quiet"]) == 0
    out = capsys.readouterr().out
    assert str(gif) in out and "body rank 2" in out and "NOT the controller behind the run's fitness" in out
    with Image.open(gif) as im:
        assert im.n_frames == 21 and im.info["duration"] == 100
    assert main(["rollout", str(runs / "ga"), "--rank", "51", "-o", str(gif)]) == 2
    assert "--rank must be in 1..50" in capsys.readouterr().err
    assert main(["rollout", str(tmp_path), "-o", str(gif)]) == 2
    assert main(["rollout", str(runs / "ga"), "--steps", "0", "-o", str(gif)]) == 2
