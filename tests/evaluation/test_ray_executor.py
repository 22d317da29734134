"""The Ray executor on a real local Ray runtime (2 CPUs): results, crash isolation, retries, timeouts."""

import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from autorobotist.evaluation import EvalJob, InlineExecutor, evaluate, make_executor

ray = pytest.importorskip("ray")

from autorobotist.evaluation.engine import CRASH_ATTEMPTS  # noqa: E402
from autorobotist.evaluation.ray_executor import RayExecutor, evaluate_in_worker  # noqa: E402


@pytest.fixture(scope="module")
def ray_runtime():
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("RAY_worker_niceness", "0")  # as RayExecutor's own local runtime: workers at normal priority
        ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)  # its own, never another's
        yield
        ray.shutdown()




def test_importing_autorobotist_does_not_import_ray():
    code = ("import sys, autorobotist, autorobotist.evaluation, autorobotist.evaluation.ray_executor, "
            "autorobotist.evaluation.shared, autorobotist.experiment.scheduler, autorobotist.experiment, "
            "autorobotist.cli.main; "
            "print('ray' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_results_equal_inline_and_each_job_once(ray_runtime, debug_jobs):
    js = debug_jobs(7)
    ex = RayExecutor(workers=2)
    assert ex.workers == 2 and ex.cluster_cpus == 2
    got = list(ex.run(js))
    assert sorted(i for i, _ in got) == list(range(7))
    by_index = dict(got)
    inline = evaluate(js, InlineExecutor())
    assert [by_index[i].fitness for i in range(7)] == [r.fitness for r in inline]
    assert all(by_index[i].job == js[i] for i in range(7))
    ex.close()
    assert ray.is_initialized(), "an executor that joined a running runtime must not shut it down"


def test_make_executor_builds_ray_lazily(ray_runtime, debug_jobs):
    ex = make_executor("ray", workers=1, timeout_s=30, cpus_per_task=1.0)
    assert isinstance(ex, RayExecutor) and ex.workers == 1 and ex.timeout_s == 30
    (r,) = evaluate(debug_jobs(1), ex)
    assert r.ok
    ex.close()


def test_crash_isolation_segfault_exit_raise_hang(ray_runtime, debug_jobs):
    good = debug_jobs(3)
    seg = debug_jobs(1, seed=1, fail="segfault")
    ext = debug_jobs(1, seed=2, fail="exit")
    rse = debug_jobs(1, seed=3, fail="raise")
    hang = debug_jobs(1, seed=4, fail="hang")
    all_jobs = [good[0], seg[0], good[1], ext[0], rse[0], hang[0], good[2]]
    ex = RayExecutor(workers=2, timeout_s=3)
    rs = evaluate(all_jobs, ex)
    assert [r.job for r in rs] == all_jobs
    assert [r.ok for r in rs] == [True, False, True, False, False, False, True]
    # the pool's policy: a job whose worker dies runs CRASH_ATTEMPTS times, then it is the body's error
    assert rs[1].error.startswith("ray worker died (WorkerCrashedError")
    assert f"all {CRASH_ATTEMPTS} attempts" in rs[1].error
    assert rs[3].error.startswith("ray worker died") and rs[3].details["attempts"] == CRASH_ATTEMPTS
    assert "requested failure" in rs[4].error  # a Python exception is an ordinary error result
    assert rs[5].error.startswith("timeout: evaluation exceeded 3 s")
    assert all(r.fitness is None for r in rs if not r.ok)
    assert ex.resubmitted == 2 * (CRASH_ATTEMPTS - 1)  # segfault and exit
    assert ex.infra_failures == 0
    # the hang was cut at its timeout, counted from its start (the whole call's wall time also counts
    # worker starts and crash restarts, which a loaded machine stretches past any fixed bound)
    assert 3 <= rs[5].wall_s < 60
    # the runtime survived: the next evaluation works
    (again,) = evaluate(good[:1], ex)
    assert again.ok and again.fitness == rs[0].fitness
    ex.close()


def test_a_body_that_always_crashes_is_tried_as_often_on_ray_as_on_the_pool(ray_runtime, tmp_path, debug_jobs):
    """One retry policy: count the runs of an always-crashing body on both executors."""
    from autorobotist.evaluation import PoolExecutor

    def counting_crash(job):  # pickled by value: counts its runs in a file, then dies
        with open(job.tag, "a") as fh:
            fh.write("x")
        os._exit(7)

    (base,) = debug_jobs(1, seed=9)
    ray_job = EvalJob(base.body, base.task, base.size, base.protocol, base.protocol_params, 0, str(tmp_path / "ray"))
    ex = RayExecutor(workers=1, task_fn=counting_crash)
    (r,) = evaluate([ray_job], ex)
    ex.close()
    assert not r.ok and (tmp_path / "ray").read_text() == "x" * CRASH_ATTEMPTS
    (crash,) = debug_jobs(1, seed=9, fail="exit")
    with PoolExecutor(1) as pool:
        (p,) = evaluate([crash], pool)
    assert p.error.startswith("worker process died (exit code 3)") and p.details["attempts"] == CRASH_ATTEMPTS


def test_lost_worker_is_resubmitted_and_counted_once(ray_runtime, tmp_path, debug_jobs):
    marker_dir = tmp_path

    def crash_once(job):  # defined here so that Ray pickles it by value
        marker = Path(job.tag)
        if not marker.exists():
            marker.write_text("crashed once")
            os._exit(1)
        return evaluate_in_worker(job)

    base = debug_jobs(2)
    tagged = [EvalJob(j.body, j.task, j.size, j.protocol, j.protocol_params, j.seed, str(marker_dir / f"m{i}"))
              for i, j in enumerate(base)]
    ex = RayExecutor(workers=2, task_fn=crash_once)
    got = list(ex.run(tagged))
    assert sorted(i for i, _ in got) == [0, 1]  # each job exactly once
    assert all(r.ok and r.details["ray_submissions"] == 2 for _, r in got)
    assert ex.resubmitted == 2
    inline = evaluate(base, InlineExecutor())
    assert [dict(got)[i].fitness for i in range(2)] == [r.fitness for r in inline]
    ex.close()


def test_thread_safe_under_a_shared_executor(ray_runtime, debug_jobs):
    from autorobotist.evaluation.shared import SharedExecutor

    ex = RayExecutor(workers=2)
    shared = SharedExecutor(ex.workers, shared=ex, name="ray")
    a, b = debug_jobs(6, seed=10), debug_jobs(6, seed=11)
    out: dict[str, list] = {}

    def drive(name, js):
        out[name] = evaluate(js, shared.executor(name))

    threads = [threading.Thread(target=drive, args=("a", a)), threading.Thread(target=drive, args=("b", b))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    shared.close()
    assert [r.job for r in out["a"]] == a and [r.job for r in out["b"]] == b
    assert [r.fitness for r in out["a"]] == [r.fitness for r in evaluate(a, InlineExecutor())]
    assert shared.stats.per_label == {"a": 6, "b": 6}


def test_cores_per_eval_asks_that_many_cpus_per_task(ray_runtime, debug_jobs):
    """cpus_per_task / cores_per_eval is the one knob: a 2-CPU node gives one 2-core slot."""
    ex = RayExecutor(cores_per_eval=2, log=lambda m: None)
    try:
        assert ex.cpus_per_task == 2.0 and ex.cores_per_eval == 2 and ex.capacity() == 1
        (r,) = evaluate(debug_jobs(1), ex)
        assert r.ok and r.job.cores == 2
    finally:
        ex.close()



def test_a_failure_of_the_evaluations_machinery_is_an_infrastructure_failure(ray_runtime, tmp_path, debug_jobs):
    """A result marked ``infrastructure`` (a PPO env helper that died, hung or went out of step) is never the
    body's: the job is resubmitted, counted as an infrastructure failure, and its node stays in."""
    from autorobotist.evaluation.types import EvalResult

    def helper_dies_once(job):  # pickled by value
        marker = Path(job.tag)
        if not marker.exists():
            marker.write_text("helper died once")
            return EvalResult(job, None, "PPO env helper process died (exit code -9)", infrastructure=True)
        return evaluate_in_worker(job)

    (base,) = debug_jobs(1, seed=12)
    job = EvalJob(base.body, base.task, base.size, base.protocol, base.protocol_params, base.seed,
                  str(tmp_path / "m"))
    ex = RayExecutor(workers=2, task_fn=helper_dies_once)
    try:
        (r,) = evaluate([job], ex)
        assert r.ok and r.details["ray_submissions"] == 2
        assert r.fitness == evaluate([base], InlineExecutor())[0].fitness
        assert ex.infra_failures == 1 and ex.resubmitted == 1 and ex.capacity() == 2
    finally:
        ex.close()
