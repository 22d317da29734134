"""A cluster none of whose nodes can evaluate: ``doctor`` answers within seconds with the per-node table.

Its own cluster (a 0-CPU head and one node whose Python cannot import the package), stopped at the end;
never ``ray stop``.
"""

import time

import pytest

ray = pytest.importorskip("ray")

from .ray_cluster_util import broken_env, local_cluster  # noqa: E402

pytestmark = pytest.mark.slow


def test_doctor_stops_waiting_when_every_node_is_excluded(tmp_path, capsys):
    from autorobotist.cli.main import main

    with local_cluster(head_cpus=0) as c:
        c.add_node(num_cpus=1, env_vars=broken_env(tmp_path))
        t0 = time.monotonic()
        code = main(["doctor", "--ray-address", c.address, "--wait", "180"])
        took = time.monotonic() - t0
    out = capsys.readouterr().out
    assert code == 1, out
    assert took < 120  # the node check's own time, not the 180 s --wait
    assert "EXCLUDED: the check failed" in out and "no CPUs: runs no evaluation" in out
    assert "0 of 2 nodes fit: no evaluation slots" in out


def test_a_secret_in_the_runtime_env_is_warned_about(capsys):
    from autorobotist.cli.commands_experiment import secret_like_vars

    assert secret_like_vars({"env_vars": {"OPENAI_API_KEY": "x", "AUTOROBOTIST_CACHE": "/c", "HF_TOKEN": "t"}}) == [
        "HF_TOKEN", "OPENAI_API_KEY"]
    assert secret_like_vars({"pip": ["x"]}) == []
