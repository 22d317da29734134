"""The Ray executor on a real multi-node Ray cluster on this machine (``ray.cluster_utils.Cluster``).

One cluster for the module: a head with 0 CPUs (it runs no evaluation), one good 1-CPU node, one
node whose Python cannot import the package and one running a stale copy of the code.  Each test
stops what it started (nodes by their handles, the cluster at the end); never ``ray stop``.
"""

import threading
import time

import pytest

ray = pytest.importorskip("ray")

from autorobotist.evaluation import InlineExecutor, evaluate  # noqa: E402
from autorobotist.evaluation.ray_executor import RayExecutor  # noqa: E402

from .ray_cluster_util import broken_env, local_cluster, stale_env  # noqa: E402

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("envs")
    with local_cluster(head_cpus=0) as c:
        c.good = c.add_node(num_cpus=1)
        c.broken = c.add_node(num_cpus=1, env_vars=broken_env(tmp))
        c.stale = c.add_node(num_cpus=1, env_vars=stale_env(tmp))
        yield c


def _state(ex, node):
    return ex.nodes.nodes[node.node_id]


def wait_for(cond, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.3)
    return False


def test_broken_and_stale_nodes_are_excluded_and_named_zero_cpu_head_works(cluster, debug_jobs):
    lines: list[str] = []
    ex = RayExecutor(address=cluster.address, log=lines.append)
    try:
        assert _state(ex, cluster.good).state == "fit"
        broken, stale = _state(ex, cluster.broken), _state(ex, cluster.stale)
        assert broken.state == "excluded" and "No module named 'autorobotist'" in broken.reason
        assert stale.state == "excluded" and "code_hash" in stale.reason
        assert _state(ex, cluster.head_node).state == "no-cpus"
        assert ex.capacity() == 1  # the 0-CPU head and the two bad nodes give no slot
        text = "\n".join(lines)
        assert f"{broken.name} excluded" in text and f"{stale.name} excluded" in text
        js = debug_jobs(5)
        rs = evaluate(js, ex)
        assert all(r.ok for r in rs)  # nothing was charged to the broken nodes
        assert [r.fitness for r in rs] == [r.fitness for r in evaluate(js, InlineExecutor())]
    finally:
        ex.close()


def test_unchecked_broken_node_failures_are_infrastructure_retried_elsewhere(cluster, debug_jobs):
    """Without the check, a task on the broken node fails at import: not the body's, retried on a good node."""
    lines: list[str] = []
    ex = RayExecutor(address=cluster.address, log=lines.append, check_nodes=False, tasks_per_slot=1)
    try:
        assert ex.capacity() == 3  # nothing is known yet: every node with CPUs counts
        js = debug_jobs(6, seed=5)
        rs = evaluate(js, ex)
        assert all(r.ok for r in rs), [r.error for r in rs]
        assert ex.infra_failures >= 1
        assert _state(ex, cluster.broken).state == "excluded"
        assert any("cannot import in the worker" in ln for ln in lines)
    finally:
        ex.close()


def test_nodes_joining_add_slots_leaving_remove_them_and_lost_evaluations_are_redone(cluster, debug_jobs):
    ex = RayExecutor(address=cluster.address, log=lambda m: None)
    extra = None
    try:
        assert ex.capacity() == 1
        extra = cluster.add_node(num_cpus=1)
        assert wait_for(lambda: ex.capacity() == 2), ex.nodes.describe()
        js = debug_jobs(4, seed=7, delay_s=3.0)
        killed = threading.Event()

        def kill_extra():  # once evaluations run on both nodes, the extra node dies mid-evaluation
            wait_for(lambda: ex.nodes.nodes[extra.node_id].inflight > 0, 30)
            time.sleep(1.0)
            cluster.remove_node(extra, allow_graceful=False)
            killed.set()

        t = threading.Thread(target=kill_extra)
        t.start()
        rs = evaluate(js, ex)
        t.join(60)
        assert killed.is_set()
        assert all(r.ok for r in rs), [r.error for r in rs]  # the lost evaluation was redone, not charged
        assert [r.fitness for r in rs] == [r.fitness for r in evaluate(js, InlineExecutor())]
        assert ex.infra_failures >= 1
        assert wait_for(lambda: ex.capacity() == 1)
        extra = None
    finally:
        if extra is not None:
            cluster.remove_node(extra)
        ex.close()


def test_ray_address_in_the_environment_joins_that_cluster_and_workers_caps(cluster, monkeypatch, debug_jobs):
    monkeypatch.setenv("RAY_ADDRESS", cluster.address)
    lines: list[str] = []
    ex = RayExecutor(workers=1, log=lines.append)  # address None: $RAY_ADDRESS, with --workers as a cap
    try:
        assert not ex.local and ex.capacity() == 1 and ex.nodes.dispatch_limit() == 1
        assert any("$RAY_ADDRESS" in ln and "caps" in ln for ln in lines)
        assert all(r.ok for r in evaluate(debug_jobs(2), ex))
    finally:
        ex.close()


def test_doctor_names_every_unfit_node(cluster, capsys):
    from autorobotist.cli.main import main

    assert main(["doctor", "--ray-address", cluster.address, "--wait", "120"]) == 1
    out = capsys.readouterr().out
    assert "this machine" in out and "check evaluation ok" in out
    assert "EXCLUDED: the check failed" in out and "No module named 'autorobotist'" in out
    assert "EXCLUDED: differs from the driver: code_hash" in out
    assert "no CPUs: runs no evaluation" in out  # the 0-CPU head
    assert "1 of 4 nodes fit: 1 evaluation slots; 2 excluded" in out


def test_an_experiment_with_broken_nodes_costs_no_budget_and_equals_inline(cluster, tmp_path):
    import csv

    from autorobotist.experiment import ExperimentSpec, run_experiment
    from autorobotist.store import RunStore

    spec = ExperimentSpec.from_dict({
        "name": "b", "protocol": "debug", "seeds": 1, "budgets": 30, "tasks": ["Walker-v0"], "sizes": [5],
        "variants": [{"name": "ga", "method": "ga"}, {"name": "auto", "method": "auto", "options": {"llm": "offline"}}],
        "table": "table1"})
    lines: list[str] = []
    ray_out = run_experiment(spec, tmp_path / "ray", executor="ray", ray_address=cluster.address, log=lines.append,
                             executor_options={"log": lines.append})
    assert ray_out.ok
    text = "\n".join(lines)
    assert text.count("excluded") >= 2 and "No module named 'autorobotist'" in text and "code_hash" in text
    rows = list(csv.DictReader((tmp_path / "ray" / "runs.csv").read_text().splitlines()))
    assert [int(r["failed"]) for r in rows] == [0, 0] and all(r["status"] == "finished" for r in rows)
    inline_out = run_experiment(spec, tmp_path / "inline", executor="inline", log=None)
    assert inline_out.ok
    for p in ray_out.final:  # evaluation by evaluation, the same as in-process
        with RunStore.open(p.path) as a, RunStore.open(tmp_path / "inline" / p.path.name) as b:
            assert [(r.body_hash, r.fitness) for r in a.evaluations()] == \
                   [(r.body_hash, r.fitness) for r in b.evaluations()]
