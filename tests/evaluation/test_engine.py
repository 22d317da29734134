"""The engine: crash isolation, timeouts, ordering and the cache (uses the instant `debug` protocol)."""

import numpy as np
import pytest

from autorobotist.evaluation import (
    EvalCache,
    EvalJob,
    EvalResult,
    InlineExecutor,
    PoolExecutor,
    evaluate,
    evaluate_iter,
)


def test_inline_results_in_job_order(debug_jobs):
    js = debug_jobs(4)
    rs = evaluate(js, InlineExecutor())
    assert [r.job for r in rs] == js
    assert all(r.ok and not r.cached for r in rs)


def test_job_key_covers_everything_but_tag(debug_jobs):
    j = debug_jobs(1)[0]
    same = EvalJob(j.body, j.task, j.size, j.protocol, dict(j.protocol_params), j.seed, tag="x")
    assert same.key == j.key
    assert EvalJob(j.body, j.task, j.size, j.protocol, j.protocol_params, seed=1).key != j.key
    assert EvalJob(j.body, j.task, 10, j.protocol, j.protocol_params, j.seed).key != j.key
    assert EvalJob(j.body, j.task, j.size, j.protocol, {**j.protocol_params, "delay_s": 1}, j.seed).key != j.key


def test_exception_is_recorded_not_zero(debug_jobs):
    js = debug_jobs(3, fail="raise")
    rs = evaluate(js, InlineExecutor())
    assert all(r.fitness is None and "requested failure" in r.error for r in rs)


def test_pool_isolates_segfault_exit_and_timeout(debug_jobs):
    good = debug_jobs(4)
    bad = debug_jobs(1, fail="segfault")
    ex = debug_jobs(1, fail="exit")
    hang = debug_jobs(1, fail="hang")
    all_jobs = [good[0], bad[0], good[1], ex[0], good[2], hang[0], good[3]]
    with PoolExecutor(2, timeout_s=8) as pool:
        rs = evaluate(all_jobs, pool)
    assert [r.job for r in rs] == all_jobs
    assert [r.ok for r in rs] == [True, False, True, False, True, False, True]
    assert "SIGSEGV" in rs[1].error
    assert "exit code 3" in rs[3].error
    assert rs[5].error.startswith("timeout")
    inline = evaluate(good, InlineExecutor())
    assert [r.fitness for r in rs if r.ok] == [r.fitness for r in inline]


def test_invalid_body_never_reaches_protocol(debug_jobs):
    from autorobotist.design import Body

    j = debug_jobs(1)[0]
    bad = EvalJob(Body(np.zeros((5, 5))), j.task, 5, j.protocol, j.protocol_params)
    (r,) = evaluate([bad])
    assert not r.ok and "empty_body" in r.error


def test_cache_hits_are_reported(tmp_path, debug_jobs):
    cache = EvalCache(tmp_path / "c.sqlite")
    js = debug_jobs(3)
    first = evaluate(js, InlineExecutor(), cache)
    assert not any(r.cached for r in first) and len(cache) == 3
    again = list(evaluate_iter(js, InlineExecutor(), EvalCache(tmp_path / "c.sqlite")))
    assert all(r.cached for _, r in again)
    assert sorted(r.fitness for _, r in again) == sorted(r.fitness for r in first)


def test_failures_are_not_cached(tmp_path, debug_jobs):
    cache = EvalCache(tmp_path / "c.sqlite")
    evaluate(debug_jobs(2, fail="raise"), InlineExecutor(), cache)
    assert len(cache) == 0


def test_unknown_executor():
    from autorobotist.evaluation import make_executor

    with pytest.raises(ValueError, match="unknown executor"):
        make_executor("quantum")


def test_cache_keeps_a_results_artifacts(tmp_path, debug_jobs):
    from autorobotist.evaluation import EvalResult

    job = debug_jobs(1)[0]
    cache = EvalCache(tmp_path / "c.sqlite")
    cache.put(EvalResult(job, 1.5, None, 0.1, artifacts={"policy": b"\x00\x01weights"}))
    hit = EvalCache(tmp_path / "c.sqlite").get(job)
    assert hit is not None and hit.cached and hit.artifacts == {"policy": b"\x00\x01weights"}
    cache.put(EvalResult(job, 2.0, None, 0.1))  # a re-put replaces them
    assert EvalCache(tmp_path / "c.sqlite").get(job).artifacts == {}


def test_a_shared_pool_whose_worker_fails_its_warm_up_stops_instead_of_failing_every_job(debug_jobs):
    """The warm-up result is checked: a broken worker aborts the shared executor (runs stop resumably)."""
    from autorobotist.evaluation.engine import Executor
    from autorobotist.evaluation.shared import ExecutorClosedError, SharedExecutor

    class Broken(Executor):
        def run(self, jobs):
            for i, job in enumerate(jobs):
                yield i, EvalResult(job, None, "ModuleNotFoundError: No module named 'evogym'", 0.0)

    shared = SharedExecutor(1, make_slot=Broken, name="pool")
    with pytest.raises(ExecutorClosedError, match=r"failed its warm-up evaluation .*No module named 'evogym'"):
        list(shared.executor("r").run(debug_jobs(3)))
    shared.close(abort=True)


def test_a_ctrl_c_during_a_worker_start_is_not_lost(monkeypatch):
    """A SIGINT landing while a pool worker starts raises KeyboardInterrupt here once the start is over
    (it used to be ignored for the start, so a Ctrl-C in that window was dropped), and leaves no worker
    behind."""
    import multiprocessing as mp
    import os
    import signal

    from autorobotist.evaluation.engine import PoolExecutor

    pool = PoolExecutor(workers=1)
    process_class = pool._ctx.Process
    real_start = process_class.start

    def start(self):
        os.kill(os.getpid(), signal.SIGINT)  # arrives inside the start's window
        real_start(self)

    monkeypatch.setattr(process_class, "start", start)
    # Python's own Ctrl-C handler, as in a terminal (a test run started in the background inherits SIGINT
    # ignored, and a Ctrl-C is then nothing to lose)
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            pool._spawn()
        assert [p for p in mp.active_children() if p.is_alive()] == []
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, set())
    finally:
        signal.signal(signal.SIGINT, inherited)


def test_a_pool_worker_ignores_ctrl_c_from_its_start(debug_jobs):
    """The parent stops the pool on Ctrl-C; its workers ignore it (no tracebacks) and do not block it."""
    import sys

    from autorobotist.evaluation.engine import PoolExecutor

    if not sys.platform.startswith("linux"):
        pytest.skip("reads /proc")
    from pathlib import Path

    pool = PoolExecutor(workers=1)
    try:
        list(pool.run(debug_jobs(1)))
        (w,) = pool._pool
        lines = Path(f"/proc/{w.proc.pid}/status").read_text().splitlines()
        status = dict(line.split(":\t", 1) for line in lines if ":\t" in line)
        bit = 1 << (2 - 1)  # SIGINT
        assert int(status["SigIgn"], 16) & bit and not int(status["SigBlk"], 16) & bit
    finally:
        pool.close()


def test_the_first_worker_is_spawned_with_ctrl_c_blocked(tmp_path):
    """multiprocessing's resource tracker starts with the first spawned process and unblocks SIGINT in the
    starting thread as it does: the pool starts it first, so even the first worker of a fresh process is
    spawned with SIGINT blocked (a Ctrl-C while it imports is then no traceback in it)."""
    import subprocess
    import sys

    script = tmp_path / "spawn.py"
    script.write_text(
        "import signal\n"
        "import multiprocessing.util as util\n"
        "seen = []\n"
        "real = util.spawnv_passfds\n"
        "def spy(path, args, passfds):\n"
        "    seen.append(('--multiprocessing-fork' in map(str, args),\n"
        "                 signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, [])))\n"
        "    return real(path, args, passfds)\n"
        "if __name__ == '__main__':\n"
        "    util.spawnv_passfds = spy\n"
        "    from autorobotist.evaluation.engine import PoolExecutor\n"
        "    pool = PoolExecutor(1)\n"
        "    pool._pool = [pool._spawn()]\n"
        "    pool.close()\n"
        "    print([blocked for worker, blocked in seen if worker])\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[True]"


def test_a_shared_executor_closed_from_one_of_its_own_slots_does_not_join_itself():
    """A lost cluster closes the shared workers from inside a slot: no 'cannot join current thread'."""
    import threading

    from autorobotist.evaluation.shared import SharedExecutor

    ex = SharedExecutor.create("inline", workers=1, warm_up=False)
    errors: list[BaseException] = []

    def close_here() -> None:
        try:
            ex.close()
        except BaseException as exc:  # the bug: RuntimeError("cannot join current thread")
            errors.append(exc)

    t = threading.Thread(target=close_here)
    with ex._lock:
        ex._threads["self"] = t  # the closing thread is one of the slots
    t.start()
    t.join(30)
    assert not errors and not t.is_alive()
    u = ex.utilisation()
    assert u["eval_fraction"] <= 1.0 and u["peak_slots"] >= 1
