"""An aborting close of a Ray experiment (SIGTERM, Ctrl-C): the slots leave first, then the runtime goes.

Runs in its own module because it needs no Ray runtime up when it starts (the executor starts its own).
"""

import threading
import time

import pytest

from autorobotist.evaluation import evaluate

ray = pytest.importorskip("ray")

from autorobotist.evaluation.ray_executor import RayExecutor  # noqa: E402


def test_an_aborting_close_stops_the_slots_before_the_runtime_goes(debug_jobs):
    """SIGTERM / Ctrl-C on a Ray experiment: the slots leave ``run()`` (their tasks cancelled) before the
    executor's own runtime shuts down, and nothing afterwards starts a fresh Ray instance."""
    from autorobotist.evaluation.ray_executor import _cancel
    from autorobotist.evaluation.shared import SharedExecutor

    assert not ray.is_initialized()
    ex = RayExecutor(workers=1, log=lambda m: None)  # owns a local runtime
    shared = SharedExecutor(ex.workers, shared=ex, name="ray")
    slow = debug_jobs(3, delay_s=20.0)
    box: dict[str, BaseException] = {}

    def drive():
        try:
            evaluate(slow, shared.executor("a"))
        except BaseException as exc:  # the aborting close makes the run raise
            box["exc"] = exc

    t = threading.Thread(target=drive)
    t.start()
    deadline = time.monotonic() + 60
    while shared.stats.first_job is None and time.monotonic() < deadline:
        time.sleep(0.1)
    t0 = time.monotonic()
    shared.close(abort=True)
    took = time.monotonic() - t0
    t.join(10)
    assert not t.is_alive() and "exc" in box
    assert took < 5.0, f"the slots took {took:.1f} s to leave run()"
    assert not ray.is_initialized(), "the executor's own runtime is shut down once the slots left"
    _cancel(ray, object())  # a late cancel (a generator finalised after close) is a no-op ...
    assert not ray.is_initialized()  # ... and does not start Ray again
