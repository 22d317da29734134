"""Wrong numbers are refused with one line and exit 2 (issue 11), and a run where everything failed exits 1."""

from __future__ import annotations

import json

import pytest

from autorobotist.cli.main import main
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.experiment import ExperimentError, ExperimentSpec

RUN = ["run", "--task", "walker", "--budget", "10", "--pop-size", "5", "--executor", "inline", "--quiet",
       "--no-cache"]


@pytest.mark.parametrize("protocol, param, name", [
    ("open-loop", "amplitude=NaN", "amplitude"),
    ("open-loop", "centre=NaN", "centre"),
    ("open-loop", "centre=Infinity", "centre"),
    ("open-loop", "centre=5", "centre"),
    ("open-loop", "amplitude=-1", "amplitude"),
    ("open-loop", "n_random=-1", "n_random"),
    ("open-loop", "n_random=2.5", "n_random"),
    ("open-loop", "episode_steps=abc", "episode_steps"),
    ("open-loop", "frequencies=[4, NaN]", "frequencies"),
    ("open-loop", "cem_phase_std=-0.1", "cem_phase_std"),
    ("debug", "delay_s=NaN", "delay_s"),
    ("debug", "delay_s=-1", "delay_s"),
    ("debug", "fail=boom", "fail"),
    ("ppo-short", "learning_rate=NaN", "learning_rate"),
    ("ppo-short", "gamma=abc", "gamma"),
])
def test_bad_protocol_parameters_exit_2_naming_the_parameter(tmp_path, capsys, protocol, param, name):
    code = main([*RUN, "--protocol", protocol, "--param", param, "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and name in err[0], err
    assert not (tmp_path / "r").exists()  # refused before anything was created


def test_protocol_parameter_types_come_from_the_config_annotations():
    assert make_protocol("open-loop", {"centre": 1.0, "amplitude": 0.3, "n_random": 2.0}).params()["n_random"] == 2.0
    assert make_protocol("open-loop", {"screen_steps": None}).params()["screen_steps"] is None
    with pytest.raises(ValueError, match=r"parameter gaits must be a list of strings, got 'walk'"):
        make_protocol("open-loop", {"gaits": "walk"})
    with pytest.raises(ValueError, match=r"parameter delay_s must be a finite number, got True"):
        make_protocol("debug", {"delay_s": True})


@pytest.mark.parametrize("flag, value", [("--timeout", "nan"), ("--timeout", "0"), ("--timeout", "-5"),
                                         ("--timeout", "inf"), ("--llm-timeout", "nan"), ("--llm-deadline", "0")])
def test_bad_timeouts_exit_2(tmp_path, capsys, flag, value):
    with pytest.raises(SystemExit) as exc:
        main([*RUN, "--protocol", "debug", flag, value, "--out", str(tmp_path / "r")])
    assert exc.value.code == 2 and "seconds" in capsys.readouterr().err


def test_bad_llm_retries_exit_2(tmp_path, capsys):
    code = main([*RUN, "--protocol", "debug", "--method", "auto", "--llm", "offline", "--llm-retries", "-1",
                 "--out", str(tmp_path / "r")])
    assert code == 2 and "--llm-retries must be an integer >= 0" in capsys.readouterr().err


def test_bad_llm_cooldown_exit_2(tmp_path, capsys):
    code = main([*RUN, "--protocol", "debug", "--method", "auto", "--llm", "offline", "--llm-cooldown", "0",
                 "--out", str(tmp_path / "r")])
    assert code == 2 and "--llm-cooldown must be an integer >= 1" in capsys.readouterr().err


def test_a_run_where_every_evaluation_failed_exits_non_zero(tmp_path, capsys):
    code = main(["run", "--task", "walker", "--budget", "5", "--pop-size", "5", "--executor", "inline", "--quiet",
                 "--no-cache", "--protocol", "debug", "--param", "fail=raise", "--out", str(tmp_path / "r")])
    assert code == 1 and "every one of the 5 evaluations failed" in capsys.readouterr().err
    assert main(["run", "--task", "walker", "--budget", "5", "--pop-size", "5", "--executor", "inline", "--quiet",
                 "--no-cache", "--protocol", "debug", "--out", str(tmp_path / "ok")]) == 0


def test_experiment_llm_options_are_checked():
    base = {"name": "x", "protocol": "debug", "seeds": 1, "budgets": 10, "tasks": ["Walker-v0"], "sizes": [5]}
    ok = {"name": "a", "method": "auto", "options": {"llm": "offline", "llm_options": {"timeout_s": 5,
                                                                                      "call_deadline_s": 20}}}
    spec = ExperimentSpec.from_dict({**base, "variants": [ok]})
    assert spec.variant("a").options["llm_options"] == {"timeout_s": 5, "call_deadline_s": 20}
    for bad, msg in (({"timeout_s": float("nan")}, "timeout_s"), ({"max_retries": -2}, "max_retries"),
                     ({"timeout": 5}, "unknown openai backend option"), ("fast", "must be a mapping")):
        v = json.loads(json.dumps(ok))
        v["options"]["llm_options"] = bad
        with pytest.raises(ExperimentError, match=msg):
            ExperimentSpec.from_dict({**base, "variants": [v]})


def test_a_corrupt_cache_is_named_and_the_run_goes_on_without_it(tmp_path, capsys):
    bad = tmp_path / "cache.sqlite"
    bad.write_bytes(b"this is not a database" * 100)
    code = main(["run", "--task", "walker", "--budget", "10", "--pop-size", "5", "--executor", "inline", "--quiet",
                 "--protocol", "debug", "--cache", str(bad), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 0 and str(bad) in err and "running without a cache" in err


def test_a_cache_failing_mid_run_is_switched_off_with_one_warning(tmp_path, capsys):
    import sqlite3

    from autorobotist.evaluation import EvalCache, InlineExecutor
    from autorobotist.run.runner import RunConfig, start_run

    class FullDisk:
        def execute(self, *a):
            raise sqlite3.OperationalError("database or disk is full")

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

    cache = EvalCache(tmp_path / "c.sqlite")
    cache._db = FullDisk()
    p = make_protocol("debug")
    out = start_run(RunConfig("Walker-v0", 5, "ga", 10, "debug", p.params(), 0, pop_size=5), tmp_path / "r",
                    executor=InlineExecutor(), cache=cache, progress=False)
    err = capsys.readouterr().err
    assert out.reason == "finished" and out.evaluations == 10
    assert err.count("disk is full") == 1 and str(tmp_path / "c.sqlite") in err


def test_a_huge_experiment_needs_yes(tmp_path, capsys):
    cfg = tmp_path / "big.yaml"
    cfg.write_text("name: big\nprotocol: paper\nseeds: 10\nbudgets: 1000\ntasks: [Walker]\n"
                   "variants: [{name: ga, method: ga}]\ntable: none\n")
    assert main(["experiment", str(cfg), "--out", str(tmp_path / "big"), "--executor", "inline"]) == 2
    err = capsys.readouterr().err
    assert "core-hours still to do" in err and "--yes" in err and not (tmp_path / "big").exists()


def test_experiment_keep_policies_flag(tmp_path, capsys):
    """``experiment --keep-policies`` overrides the config's key; a bad value is one line, exit 2, nothing made."""
    cfg = tmp_path / "small.yaml"
    cfg.write_text("name: small\nprotocol: debug\nseeds: 1\nbudgets: 4\ntasks: [Walker]\n"
                   "variants: [{name: ga, method: ga}]\ntable: none\n")
    out = tmp_path / "exp"
    assert main(["experiment", str(cfg), "--out", str(out), "--keep-policies", "best"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "got 'best'" in err and "top-K" in err and not out.exists()
    assert main(["experiment", str(cfg), "--out", str(out), "--keep-policies", "Top-2", "--dry-run"]) == 0
    assert "keep_policies top-2" in capsys.readouterr().out


@pytest.mark.parametrize("extra, msg", [(["--steps", "100000000"], "--steps must be in 1..10,000"),
                                        (["--fps", "nan"], "--fps must be a finite number"),
                                        (["--rank", "0"], "--rank must be >= 1")])
def test_rollout_bounds(tmp_path, capsys, extra, msg):
    assert main([*RUN, "--protocol", "debug", "--out", str(tmp_path / "r")]) == 0
    capsys.readouterr()
    assert main(["rollout", str(tmp_path / "r"), "-o", str(tmp_path / "x.gif"), *extra]) == 2
    assert msg in capsys.readouterr().err and not (tmp_path / "x.gif").exists()


def _children(pid: int) -> list[int]:
    import pathlib

    out = []
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _pool_workers(pid: int) -> list[int]:
    """The pool worker processes among ``pid``'s children (not multiprocessing's resource tracker)."""
    import pathlib

    out = []
    for child in _children(pid):
        try:
            cmd = pathlib.Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"--multiprocessing-fork" in cmd and b"resource_tracker" not in cmd:
            out.append(child)
    return out


def _running(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie."""
    import pathlib

    try:
        state = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_signals_stop_the_run_cleanly_without_orphans_or_tracebacks(tmp_path, sig):
    import os
    import signal
    import subprocess
    import sys
    import time

    from autorobotist.store import RunStore, lock_holder

    out = tmp_path / "r"

    def ctrl_c_as_in_a_terminal() -> None:
        # a test run started in the background (`make test &`) inherits SIGINT ignored, and so would the
        # run below (Python keeps an inherited ignore): give it the disposition a terminal's job has
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    # a budget the run cannot finish before the signal, even on a loaded machine (it is stopped at once)
    proc = subprocess.Popen([sys.executable, "-m", "autorobotist", "run", "--task", "walker", "--budget", "400",
                             "--pop-size", "10", "--protocol", "debug", "--param", "delay_s=0.5", "--workers", "2",
                             "--quiet", "--no-cache", "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=ctrl_c_as_in_a_terminal)
    try:
        deadline = time.time() + 60
        workers: list[int] = []
        while time.time() < deadline and (len(workers) < 2 or lock_holder(out) != proc.pid):
            time.sleep(0.1)
            workers = _pool_workers(proc.pid)  # both started: no worker start-up is in progress
        time.sleep(1.0)
        if sig == "SIGTERM":
            proc.send_signal(signal.SIGTERM)  # the main process only
        else:
            os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole process group
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == (143 if sig == "SIGTERM" else 130)
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    time.sleep(0.5)
    alive = [w for w in workers if _running(w)]
    assert alive == []  # no orphan worker computing on
    with RunStore.open(out, readonly=True) as s:
        assert s.status == "interrupted"


@pytest.mark.parametrize("kind", ["env", "fifo", "devzero", "binary", "huge", "folder"])
def test_bad_body_files_are_refused_without_echo_or_hang(tmp_path, capsys, kind):
    import os

    secret = "sk-live-SECRETSECRET123"
    path = tmp_path / "body"
    if kind == "env":
        path = tmp_path / ".env"
        path.write_text(f"OPENAI_API_KEY={secret}\nDB_PASSWORD=hunter2hunter2\n")
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "devzero":
        path = "/dev/zero"
    elif kind == "binary":
        path.write_bytes(bytes(range(256)) * 4)
    elif kind == "huge":
        path.write_text("H" * 2_000_000)
    else:
        path.mkdir()
    code = main(["evaluate", "--task", "walker", "--body", str(path), "--protocol", "debug", "--inline"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert secret not in err and "hunter2" not in err and len(err) < 400


def test_curve_names_the_file_it_wrote_and_report_keeps_user_files(tmp_path, capsys):
    assert main([*RUN, "--protocol", "debug", "--out", str(tmp_path / "r")]) == 0
    capsys.readouterr()
    assert main(["curve", str(tmp_path / "r"), "-o", str(tmp_path / "plot")]) == 0
    said = capsys.readouterr().out.strip().removeprefix("wrote ")
    assert said == str(tmp_path / "plot.png") and (tmp_path / "plot.png").is_file()
    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text("<p>my page</p>")
    assert main(["report", str(tmp_path / "r"), "-o", str(site)]) == 2
    assert "holds files no report wrote" in capsys.readouterr().err
    assert (site / "index.html").read_text() == "<p>my page</p>"
    assert main(["report", str(tmp_path / "r"), "-o", str(tmp_path / "rep")]) == 0
    assert main(["report", str(tmp_path / "r"), "-o", str(tmp_path / "rep")]) == 0  # its own: rewritten


def test_environment_errors_and_huge_seeds_are_one_line_exit_2(tmp_path, capsys):
    assert main([*RUN, "--protocol", "debug", "--out", str(tmp_path / "r")]) == 0
    capsys.readouterr()
    if __import__("os").path.exists("/dev/full"):
        assert main(["export", str(tmp_path / "r"), "-o", "/dev/full"]) == 2
        assert "No space left on device" in capsys.readouterr().err
    assert main([*RUN, "--protocol", "debug", "--seed", str(10**20), "--out", str(tmp_path / "s")]) == 2
    assert "--seed must be in 0..2^63-1" in capsys.readouterr().err
