"""Infrastructure failures of one evaluation on Ray: never the body's, and after ``INFRA_RETRIES`` of them
the executor gives up with one line (the shared executor then stops the runs resumably).

The failure is a real one of Ray's: a job ``runtime_env`` whose conda environment cannot be set up
(no conda here) fails every task with ``RuntimeEnvSetupError`` before the task runs, on any node.
The executor starts its own local runtime and shuts it down (never ``ray stop``).
"""

import shutil

import pytest

ray = pytest.importorskip("ray")

from autorobotist.evaluation.ray_executor import INFRA_RETRIES, RayClusterError, RayExecutor  # noqa: E402

pytestmark = pytest.mark.slow


@pytest.mark.skipif(shutil.which("conda") is not None, reason="needs a machine without conda (the failure)")
def test_five_infrastructure_failures_of_one_job_stop_it_with_one_line(debug_jobs):
    assert INFRA_RETRIES == 5
    if ray.is_initialized():  # another module's runtime: this test needs its own job runtime_env
        ray.shutdown()
    ex = RayExecutor(workers=1, check_nodes=False, runtime_env={"conda": "autorobotist-no-such-env"},
                     log=lambda msg: None)
    try:
        got = []
        with pytest.raises(RayClusterError) as caught:
            for item in ex.run(debug_jobs(1)):
                got.append(item)
        assert got == []  # no result: neither a fitness nor an error charged to the body
        msg = str(caught.value)
        assert "\n" not in msg
        assert msg.startswith(f"evaluation 0 failed {INFRA_RETRIES} times for reasons of the cluster, not the body "
                              "(last: RuntimeEnvSetupError"), msg
        assert ex.infra_failures == INFRA_RETRIES and ex.resubmitted == INFRA_RETRIES - 1
        assert ex.capacity() == 1  # a failure that is not the node's leaves it in
    finally:
        ex.close()
