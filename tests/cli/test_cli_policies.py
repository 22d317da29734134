"""`run --keep-policies` keeps the trained PPO controllers; `rollout` then shows the one that earned the fitness."""

import subprocess
import sys

import pytest

from autorobotist.store.run import RunStore, ranked_records

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")

TINY_PPO = ["--protocol", "ppo-short", "--param", "total_timesteps=1024", "--param", "eval_interval=1"]


def cli(*args):
    return subprocess.run([sys.executable, "-m", "autorobotist", *args], capture_output=True, text=True, timeout=600)


def test_keep_policies_top_k_and_rollout_under_the_trained_controller(tmp_path):
    run = tmp_path / "ppo"
    out = cli("run", "--task", "Walker-v0", "--method", "ga", "--budget", "3", "--pop-size", "3", *TINY_PPO,
              "--keep-policies", "top-1", "--workers", "1", "--quiet", "--out", str(run))
    assert out.returncode == 0, out.stderr
    with RunStore.open(run, readonly=True) as store:
        ranked = ranked_records(store.evaluations())
    assert len(ranked) == 3
    kept = sorted(p.stem for p in (run / "policies").glob("*.npz"))
    assert kept == [ranked[0].body_hash]  # only the best body's controller stays

    gif = tmp_path / "best.gif"
    roll = cli("rollout", str(run), "--rank", "1", "-o", str(gif), "--quiet")
    assert roll.returncode == 0, roll.stderr
    assert "trained ppo-short policy" in roll.stdout and "NOT the controller" not in roll.stdout
    # the closed-loop rollout repeats the best evaluation episode exactly
    assert f"episode return {ranked[0].fitness:.4f}" in roll.stdout and gif.stat().st_size > 0

    # a body whose policy was not kept falls back to a labelled substitute gait
    roll2 = cli("rollout", str(run), "--rank", "2", "-o", str(tmp_path / "second.gif"), "--quiet")
    assert roll2.returncode == 0, roll2.stderr
    assert "not the trained ppo-short policy" in roll2.stdout and "NOT the controller" in roll2.stdout


def test_keep_policies_refuses_a_bad_spec(tmp_path):
    out = cli("run", "--task", "Walker-v0", "--method", "ga", "--budget", "2", "--protocol", "debug",
              "--keep-policies", "best-3", "--out", str(tmp_path / "r"))
    assert out.returncode == 2 and "--keep-policies must be" in out.stderr
    assert not (tmp_path / "r").exists()
