"""Hostile inputs, round two (issue 21), through the command line: one line and exit 2, never a lost run."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from autorobotist.cli.main import main

RUN = ["run", "--task", "walker", "--budget", "50", "--executor", "inline", "--quiet", "--no-cache",
       "--protocol", "debug"]


@pytest.fixture(scope="module")
def auto_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("hostile") / "auto"
    assert main([*RUN, "--method", "auto", "--llm", "offline", "--out", str(out)]) == 0
    return out


def _one_line_exit_2(capsys, code: int, *needles: str) -> str:
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "internal error" not in err and "Traceback" not in err
    for n in needles:
        assert n in err, err
    return err


# ----- body files through `evaluate` ----------------------------------------------------------------
@pytest.mark.parametrize("kind", ["json_bigint", "json_bigfloat", "json_5000_digits", "json_deep", "json_strings",
                                  "text_bigint", "npz_bigfloat", "npz_deep", "npz_strings", "npz_truncated",
                                  "npz_objects"])
def test_evaluate_refuses_hostile_body_files(tmp_path, capsys, kind) -> None:
    fmt, what = kind.split("_", 1)
    path = tmp_path / f"body.{'txt' if fmt == 'text' else fmt}"
    if fmt == "json":
        text = {"bigint": json.dumps({"body": [[10**30] * 5] * 5}),
                "bigfloat": json.dumps({"body": [[1e30] * 5] * 5}),
                "5000_digits": '{"body": [[' + "1" * 5000 + "]]}",
                "deep": "[" * 200_000 + "]" * 200_000,
                "strings": json.dumps({"body": [["3"] * 5] * 5})}[what]
        path.write_text(text)
    elif fmt == "text":
        path.write_text("\n".join([" ".join([str(10**30)] * 5)] * 5))
    elif what == "truncated":
        np.savez(path, np.full((5, 5), 3.0), np.zeros((2, 0)))
        path.write_bytes(path.read_bytes()[:-60])
    else:
        arr = {"bigfloat": np.full((5, 5), 1e30), "deep": np.ones((5, 5, 5)),
               "strings": np.full((5, 5), "3"), "objects": np.array([[10**30] * 5] * 5, dtype=object)}[what]
        np.savez(path, arr, np.zeros((2, 0)))
    code = main(["evaluate", "--task", "walker", "--body", str(path), "--protocol", "debug", "--inline"])
    _one_line_exit_2(capsys, code)


def test_a_store_row_with_a_huge_voxel_is_a_clear_refusal(tmp_path, capsys) -> None:
    out = tmp_path / "ga"
    assert main([*RUN, "--method", "ga", "--out", str(out)]) == 0
    capsys.readouterr()
    con = sqlite3.connect(out / "run.sqlite")
    best = con.execute("SELECT eval_index FROM evaluations ORDER BY fitness DESC LIMIT 1").fetchone()[0]
    con.execute("UPDATE evaluations SET body=? WHERE eval_index=?", (json.dumps([[10**30] * 5] * 5), best))
    con.commit()
    con.close()
    _one_line_exit_2(capsys, main(["show", str(out)]), "small integers")
    _one_line_exit_2(capsys, main(["export", str(out), "--format", "npz", "-o", str(tmp_path / "npz")]))


# ----- commands never write onto a run's files (Medium 1) --------------------------------------------
@pytest.mark.parametrize("argv", [
    ["export", "{run}", "-o", "{run}/run.sqlite"],
    ["export", "{run}", "--format", "jsonl", "-o", "{run}/run.sqlite"],
    ["export", "{run}", "-o", "{run}/config.json"],
    ["export", "{run}", "--format", "npz", "-o", "{run}"],
    ["library", "export", "{run}", "-o", "{run}/run.sqlite"],
    ["library", "export", "{run}", "-o", "{run}/library.json"],
    ["rollout", "{run}", "-o", "{run}/run.sqlite"],
    ["curve", "{run}", "-o", "{run}/run.sqlite"],
    ["export", "{run}", "-o", "{link}/run.sqlite"],
])
def test_no_command_writes_onto_a_run_folder(auto_run, tmp_path, capsys, argv) -> None:
    link = tmp_path / "link"
    link.symlink_to(auto_run)
    before = {p.name: p.read_bytes() for p in auto_run.iterdir() if p.is_file()}
    code = main([a.format(run=auto_run, link=link) for a in argv])
    _one_line_exit_2(capsys, code, "inside the run folder")
    after = {p.name: p.read_bytes() for p in auto_run.iterdir() if p.is_file()}
    assert after == before
    assert main(["show", str(auto_run)]) == 0


def test_exports_folder_of_a_run_and_outside_paths_still_work(auto_run, tmp_path, capsys) -> None:
    (auto_run / "exports").mkdir()
    assert main(["export", str(auto_run), "-o", str(auto_run / "exports" / "all.csv")]) == 0
    assert main(["export", str(auto_run), "-o", str(tmp_path / "all.jsonl"), "--format", "jsonl"]) == 0
    assert main(["library", "export", str(auto_run), "-o", str(tmp_path / "lib.json")]) == 0
    assert (auto_run / "exports" / "all.csv").read_text().startswith("eval_index,")
    shutil.rmtree(auto_run / "exports")


# ----- terminal output (Medium 6, Low: scrubbing after stripping) --------------------------------------
EVIL = "\x1b]0;pwned title\x07\x1b[2J\x1b[31mred\x1b[0m \u202eevil\r over\x08"
CONTROL = ("\x1b", "\x07", "\u202e", "\r", "\x08")


def test_library_show_strips_control_and_bidi_characters(auto_run, tmp_path, capsys) -> None:
    run = tmp_path / "evil"
    shutil.copytree(auto_run, run)
    lib = json.loads((run / "library.json").read_text())
    skill = next(iter(lib["skills"].values())) if isinstance(lib["skills"], dict) else lib["skills"][0]
    skill["l1"]["condition"] = f"a beam {EVIL} on legs"
    (run / "library.json").write_text(json.dumps(lib))
    capsys.readouterr()
    assert main(["library", "show", str(run)]) == 0
    out = capsys.readouterr().out
    assert "a beam" in out and "evil" in out and not any(c in out for c in CONTROL), repr(out[:300])
    assert main(["library", "export", str(run)]) == 0  # a data file: passed through as written
    exported = json.loads(capsys.readouterr().out)
    skills = exported["skills"].values() if isinstance(exported["skills"], dict) else exported["skills"]
    assert f"a beam {EVIL} on legs" in [s["l1"]["condition"] for s in skills]


def test_a_secret_split_by_a_control_character_is_still_scrubbed(monkeypatch) -> None:
    from autorobotist.llm.sanitize import REDACTED, register_secret, scrub, scrub_text

    key = "sk-canary-4f1e9d2c7b3a"
    register_secret(key)
    hidden = key[:6] + "\x07" + key[6:]
    assert scrub(f"echo {hidden} here") == f"echo {REDACTED} here"
    stored = scrub_text(json.dumps({"reasoning": f"echo {hidden}", "other": "line\nbreak"}))
    assert key[6:] not in stored and REDACTED in stored
    assert scrub_text(json.dumps({"plain": "line\nbreak"})) == json.dumps({"plain": "line\nbreak"})


def test_evaluate_inline_json_prints_only_json(tmp_path) -> None:
    """EvoGym's "Using Evolution Gym Simulator" banner no longer precedes the JSON on stdout (a Low)."""
    import subprocess
    import sys

    body = tmp_path / "b.json"
    body.write_text(json.dumps({"body": [[3, 3, 3, 3, 3]] * 5}))
    tiny = ["--param", "n_structured=1", "--param", "n_random=0", "--param", "cem_iterations=0",
            "--param", "screen_steps=null", "--param", "episode_steps=20", "--param", "frequencies=[4.0]"]
    proc = subprocess.run([sys.executable, "-m", "autorobotist", "evaluate", "--task", "walker", "--body", str(body),
                           "--protocol", "open-loop", *tiny, "--inline", "--json", "--no-cache"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["fitness"] is not None  # the whole of stdout is the JSON


# ----- Lows ----------------------------------------------------------------------------------------
GA = ["run", "--task", "walker", "--budget", "10", "--pop-size", "5", "--executor", "inline", "--quiet",
      "--protocol", "debug", "--method", "ga"]


def test_an_infinite_cached_fitness_is_a_corrupt_row_and_show_json_stays_json(tmp_path, capsys) -> None:
    cache = tmp_path / "c.sqlite"
    assert main([*GA, "--cache", str(cache), "--out", str(tmp_path / "a")]) == 0
    con = sqlite3.connect(cache)
    con.execute("UPDATE evaluations SET fitness = ?", (float("inf"),))
    con.commit()
    con.close()
    capsys.readouterr()
    assert main([*GA, "--cache", str(cache), "--out", str(tmp_path / "b")]) == 0
    err = capsys.readouterr().err
    assert "WARNING: evaluation cache" in err and "not a finite number" in err
    con = sqlite3.connect(tmp_path / "b" / "run.sqlite")
    fits = [f for (f,) in con.execute("SELECT fitness FROM evaluations")]
    con.execute("UPDATE evaluations SET fitness = ? WHERE eval_index = 0", (float("inf"),))  # a tampered store
    con.commit()
    con.close()
    assert fits and all(f is not None and f != float("inf") for f in fits)
    assert main(["show", str(tmp_path / "b"), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"bare {c} in JSON"))
    assert shown["best_fitness"] == "inf"


def test_markdown_table_cells_cannot_split_rows_or_inject_markup() -> None:
    from autorobotist.experiment.tables import md_cell

    assert md_cell("a|b\n<script>x</script>\x1b[2J") == "a\\|b &lt;script&gt;x&lt;/script&gt;"
    assert md_cell("Walker 5×5") == "Walker 5×5"


@pytest.mark.parametrize("url", ["not-a-url", "ftp://example.org/v1", "http://", "http://host:port/v1"])
def test_a_base_url_that_is_not_http_is_refused_at_start(tmp_path, capsys, monkeypatch, url) -> None:
    monkeypatch.setenv("OPENAI_BASE_URL", url)
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test-notaurl-000000")
    code = main([*RUN, "--method", "auto", "--llm", "openai:m", "--out", str(tmp_path / "r")])
    _one_line_exit_2(capsys, code, "is not an http:// or https:// URL")
    assert not (tmp_path / "r").exists()


def test_more_workers_than_cores_is_a_warning(tmp_path, capsys) -> None:
    assert main([*GA, "--no-cache", "--workers", "1000", "--out", str(tmp_path / "w")]) == 0
    assert "WARNING: --workers 1000 is more than" in capsys.readouterr().err


@pytest.mark.parametrize("protocol, param, name", [
    ("open-loop", "n_random=100000000000000000000000", "n_random"),
    ("open-loop", "episode_steps=1000000000", "episode_steps"),
    ("ppo-short", "total_timesteps=100000000000000000000000", "total_timesteps"),
    ("ppo-short", "n_envs=10000000", "n_envs"),
    ("ppo-short", "net_arch=[100000000]", "net_arch"),
])
def test_protocol_counts_have_an_upper_bound(tmp_path, capsys, protocol, param, name) -> None:
    code = main([*GA, "--no-cache", "--protocol", protocol, "--param", param, "--out", str(tmp_path / "r")])
    _one_line_exit_2(capsys, code, name, "at most")
    assert not (tmp_path / "r").exists()
