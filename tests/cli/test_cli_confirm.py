"""``autorobotist confirm``: a finished run's top distinct bodies on fresh seeds, crash-safe, shown by show/compare."""

import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autorobotist.cli.main import main
from autorobotist.design import Body
from autorobotist.evaluation import InlineExecutor, evaluate
from autorobotist.evaluation.types import EvalJob
from autorobotist.run.confirm import SEED_WINDOW, confirm_seeds, top_bodies
from autorobotist.store import RunLock, RunStore
from autorobotist.store.confirm import confirmations

DEBUG = ["--protocol", "debug", "--no-cache", "--quiet", "--executor", "inline"]


def ga_run(out: Path, budget: int = 30, seed: int = 3, *extra: str) -> Path:
    assert main(["run", "--task", "Walker-v0", "--budget", str(budget), "--seed", str(seed), "--out", str(out),
                 *DEBUG, *extra]) == 0
    return out


def search_rows(run: Path) -> list[tuple]:
    con = sqlite3.connect(f"file:{run / 'run.sqlite'}?mode=ro", uri=True)
    rows = con.execute("SELECT eval_index, body_hash, fitness, seed FROM evaluations ORDER BY eval_index").fetchall()
    con.close()
    return rows


def n_confirmed(run: Path) -> int:
    try:
        con = sqlite3.connect(f"file:{run / 'run.sqlite'}?mode=ro", uri=True, timeout=5)
        n = con.execute("SELECT COUNT(*) FROM confirmations WHERE fitness IS NOT NULL").fetchone()[0]
        con.close()
        return int(n)
    except sqlite3.OperationalError:
        return 0


def test_confirm_seeds_are_deterministic_fresh_and_far_from_the_run_seed():
    for run_seed in (0, 1, 7, 2**62 - 1, 2**63 - 1):
        seeds = confirm_seeds(run_seed, 6)
        assert seeds == confirm_seeds(run_seed, 6) and seeds[:2] == confirm_seeds(run_seed, 2)
        assert len(set(seeds)) == 6 and all(0 <= s < 2**62 for s in seeds)
        assert all(abs(s - run_seed) > SEED_WINDOW for s in seeds)
        assert all(abs(a - b) > SEED_WINDOW for i, a in enumerate(seeds) for b in seeds[i + 1:])
    assert confirm_seeds(0, 2) != confirm_seeds(1, 2)


def test_confirm_evaluates_the_top_distinct_bodies_on_fresh_seeds_and_show_reports_them(tmp_path, capsys):
    run = ga_run(tmp_path / "ga")
    before = search_rows(run)
    capsys.readouterr()
    assert main(["show", str(run)]) == 0
    assert "max fitness not confirmed" in capsys.readouterr().out
    assert main(["show", str(run), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["confirmed"] is None

    assert main(["confirm", str(run), "--top", "3", "--seeds", "2", "--no-cache", "--executor", "inline"]) == 0
    out = capsys.readouterr().out
    assert "top 3 bodies x 2 fresh seeds: 6 evaluated (0 failed), 0 already stored" in out
    assert search_rows(run) == before  # the search's own records are untouched
    with RunStore.open(run, readonly=True) as store:
        recs = store.evaluations()
        cfg = store.config
        rows = confirmations(store)
    top = top_bodies(recs, 3)
    assert len({r.body_hash for r in top}) == 3
    fitness = [r.fitness for r in recs if r.fitness is not None]
    assert top[0].fitness == max(fitness)
    fresh = confirm_seeds(3, 2)
    assert 3 not in fresh
    assert sorted((c.rank, c.body_hash, c.seed) for c in rows) == sorted(
        (k, r.body_hash, s) for k, r in enumerate(top, 1) for s in fresh)
    # each stored confirmation is what the evaluation engine gives for that body on that seed
    jobs = [EvalJob(Body.from_list(c.body), "Walker-v0", 5, "debug", cfg["protocol_params"], c.seed) for c in rows]
    assert [r.fitness for r in evaluate(jobs, InlineExecutor())] == [c.fitness for c in rows]
    assert all(c.fitness != c.search_fitness for c in rows)  # the debug fitness depends on the seed

    assert main(["show", str(run), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    c = s["confirmed"]
    assert c["label"] == "confirmed, mean over 2 fresh seeds" and c["seeds"] == fresh and c["complete"]
    mine = sorted(x.fitness for x in rows if x.rank == 1)
    assert c["best"]["body_hash"] == top[0].body_hash and c["best"]["mean"] == pytest.approx(sum(mine) / 2)
    assert (c["best"]["min"], c["best"]["max"]) == (mine[0], mine[1])
    means = {b["body_hash"]: b["mean"] for b in c["bodies"]}
    assert c["best_confirmed"]["mean"] == max(means.values())
    assert s["best_fitness"] == max(fitness)  # the paper's max fitness stays what the search stored
    assert main(["show", str(run)]) == 0
    text = capsys.readouterr().out
    assert "confirmed fitness of the best body (mean over 2 fresh seeds): " in text
    assert f"best confirmed body {c['best_confirmed']['body_hash']}" in text

    # again: everything is stored, nothing is evaluated
    assert main(["confirm", str(run), "--top", "3", "--seeds", "2", "--no-cache", "--executor", "inline"]) == 0
    assert "0 evaluated (0 failed), 6 already stored" in capsys.readouterr().out


def test_compare_shows_the_confirmed_fitness_beside_the_maximal_fitness(tmp_path, capsys):
    a, b = ga_run(tmp_path / "a", 30, 1), ga_run(tmp_path / "b", 30, 2)
    assert main(["confirm", str(a), "--top", "2", "--seeds", "2", "--no-cache", "--executor", "inline"]) == 0
    capsys.readouterr()
    assert main(["compare", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("confirmed"))
    assert "not conf." in line and "confirmed, mean over 2 fresh seeds" in line
    assert "baseline: max fitness not confirmed" in out
    assert main(["compare", str(a), str(b), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["confirmed_b"] is None and d["confirmed_a"]["top"] == 2
    assert main(["confirm", str(a), "--top", "2", "--seeds", "2", "--no-cache", "--executor", "inline", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == d["confirmed_a"]  # nothing new to evaluate: the same confirmation


def test_confirm_prints_a_line_per_finished_evaluation_unless_quiet(tmp_path, capsys):
    run = ga_run(tmp_path / "ga", 20)
    capsys.readouterr()
    assert main(["confirm", str(run), "--top", "2", "--seeds", "2", "--no-cache", "--executor", "inline"]) == 0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip().startswith("body #")]
    with RunStore.open(run, readonly=True) as store:
        rows = confirmations(store)
    assert len(lines) == len(rows) == 4
    for c in rows:
        assert any(f"body #{c.rank} {c.body_hash[:12]} seed {c.seed}: fitness {c.fitness:.4f}" in ln for ln in lines)
    other = ga_run(tmp_path / "ga2", 20)
    capsys.readouterr()
    assert main(["confirm", str(other), "--top", "2", "--seeds", "2", "--no-cache", "--executor", "inline",
                 "--quiet"]) == 0
    captured = capsys.readouterr()
    assert "body #" not in captured.err and "4 evaluated (0 failed)" in captured.out


def test_confirm_refuses_bad_input_in_one_line(tmp_path, capsys):
    run = ga_run(tmp_path / "ga", 20)
    for args, message in ((["--top", "0"], "--top must be >= 1, got 0"), (["--seeds", "0"], "--seeds must be >= 1")):
        assert main(["confirm", str(run), *args]) == 2
        assert message in capsys.readouterr().err
    assert main(["confirm", str(tmp_path / "nope")]) == 2
    assert "is not a run folder (no run.sqlite)" in capsys.readouterr().err
    lock = RunLock(run).acquire()  # a process still writing the run
    try:
        assert main(["confirm", str(run), "--no-cache", "--executor", "inline"]) == 2
        assert f"is being written by process {os.getpid()}" in capsys.readouterr().err
    finally:
        lock.release()
    with RunStore.open(run, writer=True) as store:  # a run whose search did not finish
        store.set_meta("status", "interrupted")
    assert main(["confirm", str(run), "--no-cache", "--executor", "inline"]) == 2
    err = capsys.readouterr().err
    assert "is interrupted, not finished" in err and "resume" in err and len(err.strip().splitlines()) == 1
    assert n_confirmed(run) == 0


@pytest.mark.slow
def test_kill_9_during_confirm_then_confirm_again_finishes_only_what_is_missing(tmp_path, capsys):
    run = ga_run(tmp_path / "cut", 30, 5, "--param", "delay_s=0.4")
    shutil.copytree(run, tmp_path / "ref")
    cmd = ["confirm", "--top", "5", "--seeds", "2", "--no-cache", "--executor", "pool", "--workers", "1"]
    proc = subprocess.Popen([sys.executable, "-m", "autorobotist", *cmd, str(run)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while n_confirmed(run) < 3 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)
    assert proc.poll() is None, "confirm finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    kept = n_confirmed(run)
    assert 3 <= kept < 10
    capsys.readouterr()
    assert main([*cmd[:1], str(run), *cmd[1:]]) == 0
    assert f"{10 - kept} evaluated (0 failed), {kept} already stored" in capsys.readouterr().out
    assert main([*cmd[:1], str(tmp_path / "ref"), *cmd[1:]]) == 0
    with RunStore.open(run, readonly=True) as a, RunStore.open(tmp_path / "ref", readonly=True) as b:
        got = [(c.rank, c.body_hash, c.seed, c.fitness) for c in confirmations(a)]
        want = [(c.rank, c.body_hash, c.seed, c.fitness) for c in confirmations(b)]
    assert len(got) == 10 and got == want


@pytest.mark.slow
def test_confirm_on_a_local_ray_runtime_gives_the_pools_results(tmp_path, capsys):
    pytest.importorskip("ray")
    run = ga_run(tmp_path / "ray", 20, 4)
    shutil.copytree(run, tmp_path / "pool")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2] / "src")}
    env.pop("RAY_ADDRESS", None)
    res = subprocess.run([sys.executable, "-m", "autorobotist", "confirm", str(run), "--top", "3", "--seeds", "1",
                          "--no-cache", "--executor", "ray", "--workers", "1"], capture_output=True, text=True,
                         env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "3 evaluated (0 failed), 0 already stored" in res.stdout
    assert main(["confirm", str(tmp_path / "pool"), "--top", "3", "--seeds", "1", "--no-cache", "--executor", "pool",
                 "--workers", "1"]) == 0
    with RunStore.open(run, readonly=True) as a, RunStore.open(tmp_path / "pool", readonly=True) as b:
        assert [(c.body_hash, c.seed, c.fitness) for c in confirmations(a)] == [
            (c.body_hash, c.seed, c.fitness) for c in confirmations(b)]


def test_confirm_reads_and_writes_the_evaluation_cache(tmp_path, capsys):
    run = ga_run(tmp_path / "a", 20, 6)
    shutil.copytree(run, tmp_path / "b")
    cache = str(tmp_path / "cache.sqlite")
    for folder in ("a", "b"):
        assert main(["confirm", str(tmp_path / folder), "--top", "2", "--seeds", "2", "--cache", cache,
                     "--executor", "inline"]) == 0
    with RunStore.open(tmp_path / "a", readonly=True) as a, RunStore.open(tmp_path / "b", readonly=True) as b:
        first, second = confirmations(a), confirmations(b)
    assert not any(c.cached for c in first) and all(c.cached for c in second)  # the copy's are cache hits
    assert [(c.body_hash, c.seed, c.fitness) for c in first] == [(c.body_hash, c.seed, c.fitness) for c in second]
