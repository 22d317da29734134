"""The real CLI on tiny budgets, including `kill -9` of a running `autorobotist run` and resume."""

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autorobotist.cli.main import main

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from run_reads import n_evals

TINY_OPEN_LOOP = ["--protocol", "open-loop", "--param", "n_structured=2", "--param", "n_random=0",
                  "--param", "cem_iterations=0", "--param", "screen_steps=null", "--param", "episode_steps=40",
                  "--param", "frequencies=[4.0]"]


def cli(*args):
    return subprocess.run([sys.executable, "-m", "autorobotist", *args], capture_output=True,
                          text=True, timeout=600)


def records(run: Path):
    con = sqlite3.connect(run / "run.sqlite")
    rows = con.execute("SELECT eval_index, body_hash, fitness, parent, origin FROM evaluations "
                       "ORDER BY eval_index").fetchall()
    con.close()
    return rows


@pytest.mark.slow
def test_kill_9_then_resume_gives_identical_run(tmp_path):
    common = ["run", "--task", "Walker-v0", "--size", "5", "--method", "ga", "--budget", "40", "--seed", "7",
              "--workers", "2", "--no-cache", "--quiet", *TINY_OPEN_LOOP]
    ref = cli(*common, "--out", str(tmp_path / "ref"))
    assert ref.returncode == 0, ref.stderr
    # the same run, killed with SIGKILL (whole process group: workers die too) mid-generation
    proc = subprocess.Popen([sys.executable, "-m", "autorobotist", *common, "--out",
                             str(tmp_path / "cut")], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.time() + 300
    while n_evals(tmp_path / "cut") < 30 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    killed_at = n_evals(tmp_path / "cut")
    assert 30 <= killed_at < 40
    show = cli("show", str(tmp_path / "cut"), "--json")
    assert show.returncode == 0 and json.loads(show.stdout)["status"] == "interrupted"  # no process holds it (issue 11)
    res = cli("resume", str(tmp_path / "cut"), "--workers", "2", "--no-cache", "--quiet")
    assert res.returncode == 0, res.stderr
    assert records(tmp_path / "cut") == records(tmp_path / "ref")
    a = json.loads(cli("show", str(tmp_path / "ref"), "--json").stdout)
    b = json.loads(cli("show", str(tmp_path / "cut"), "--json").stdout)
    assert a["best_fitness"] == b["best_fitness"] and b["status"] == "finished" and b["evaluations"] == 40


def test_run_show_compare_curve_export(tmp_path, capsys):
    for name, seed in (("a", 1), ("b", 2)):
        assert main(["run", "--task", "walker", "--size", "5", "--budget", "30", "--seed", str(seed),
                     "--protocol", "debug", "--out", str(tmp_path / name), "--executor", "inline",
                     "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "finished: 30/30 evaluations" in out
    assert main(["show", str(tmp_path / "a"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    for key in ("status", "evaluations", "budget", "best_fitness", "best_body"):
        assert key in s
    assert s["evaluations"] == 30 and s["budget"] == 30 and s["status"] == "finished"
    assert main(["show", str(tmp_path / "a")]) == 0
    assert "best fitness" in capsys.readouterr().out
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--json"]) == 0
    c = json.loads(capsys.readouterr().out)
    assert {"max_fitness_a", "max_fitness_b", "delta", "S", "L"} <= set(c)
    assert c["delta"] == pytest.approx(c["max_fitness_a"] - c["max_fitness_b"])
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    assert "maximal fitness" in capsys.readouterr().out
    png = tmp_path / "curve.png"
    assert main(["curve", str(tmp_path / "a"), str(tmp_path / "b"), "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    csv_path = tmp_path / "a.csv"
    assert main(["export", str(tmp_path / "a"), "--format", "csv", "-o", str(csv_path)]) == 0
    import csv

    rows = list(csv.DictReader(csv_path.open()))
    assert len(rows) == 30
    assert {"eval_index", "body", "fitness", "parent", "origin", "error"} <= set(rows[0])
    assert main(["export", str(tmp_path / "a"), "--format", "jsonl", "-o", str(tmp_path / "a.jsonl")]) == 0
    lines = (tmp_path / "a.jsonl").read_text().splitlines()
    assert len(lines) == 30 and json.loads(lines[0])["eval_index"] == 0
    assert main(["export", str(tmp_path / "a"), "--format", "npz", "-o", str(tmp_path / "npz")]) == 0
    assert len(list((tmp_path / "npz").glob("*.npz"))) == 30


def test_compare_different_budgets_refuses_or_truncates(tmp_path, capsys):
    for name, budget in (("a", 30), ("b", 40)):
        main(["run", "--task", "Walker-v0", "--budget", str(budget), "--protocol", "debug", "--out",
              str(tmp_path / name), "--executor", "inline", "--quiet"])
    capsys.readouterr()
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b")]) == 2
    assert "30" in capsys.readouterr().err
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--truncate", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["budget"] == 30


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "--task", "Flyer-v0", "--out", "x"], "unknown task"),
        (["run", "--task", "Walker-v0", "--size", "7", "--out", "x"], "size 7"),
        (["run", "--task", "Walker-v0", "--protocol", "magic", "--out", "x"], "unknown protocol"),
        (["run", "--task", "Walker-v0", "--budget", "0", "--out", "x"], "--budget"),
        (["run", "--task", "Walker-v0", "--param", "nope", "--out", "x"], "KEY=VALUE"),
        (["run", "--task", "Walker-v0", "--param", "bogus=1", "--out", "x"], "no parameter"),
        (["run", "--task", "Walker-v0", "--method", "ga", "--no-merge", "--out", "x"], "--method auto"),
        (["resume", "nowhere"], "not a run folder"),
        (["show", "nowhere"], "not a run folder"),
    ],
)
def test_bad_input_is_one_line_error(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_compare_refuses_runs_under_different_protocols_and_labels_the_protocol(tmp_path, capsys):
    main(["run", "--task", "Walker-v0", "--budget", "10", "--protocol", "debug", "--out", str(tmp_path / "a"),
          "--executor", "inline", "--quiet"])
    main(["run", "--task", "Walker-v0", "--budget", "10", "--protocol", "debug", "--param", "fail_prefix=zz",
          "--out", str(tmp_path / "b"), "--executor", "inline", "--quiet"])
    capsys.readouterr()
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "differ in protocol parameters" in err and "different quantity" in err
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "a")]) == 0
    assert "fitness protocol: debug, Walker-v0 5x5" in capsys.readouterr().out


def test_library_browsers_flag_a_contradiction(tmp_path, capsys):
    """Issue 12, item 7: a library holding a claim as both a positive and a negative rule (written before
    contradictions were folded) is shown with a comment, not as two truths."""
    from autorobotist.report.html import write_report
    from autorobotist.skills.library import SkillLibrary

    assert main(["run", "--task", "Pusher-v0", "--method", "auto", "--llm", "offline", "--budget", "25",
                 "--protocol", "debug", "--executor", "inline", "--quiet", "--out", str(tmp_path / "r")]) == 0
    lib = SkillLibrary()
    lib.add_skill("beam_pusher", ["Pusher-v0"], "beam",
                  "a rigid horizontal beam carried by two or more actuated legs that push against the ground", 0)
    s = lib.get("beam_pusher")
    s.new_leaf("positive", "more_actuators", "more actuator voxels in the legs", 0).add_evidence(1, 0.5)
    s.new_leaf("negative", "more_actuators", "too many actuator voxels", 0).add_evidence(2, -0.7)
    lib.save(tmp_path / "r" / "library.json")
    capsys.readouterr()
    assert main(["library", "show", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "CONTRADICTION: neg_1 states the same claim" in out and "CONTRADICTION: pos_0 states" in out
    html = write_report([tmp_path / "r"], tmp_path / "rep").read_text()
    assert "contradiction: neg_1 states the same claim with the opposite polarity" in html
