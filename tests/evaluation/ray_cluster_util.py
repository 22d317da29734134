"""A multi-node Ray cluster on this machine for tests: own temp dir, stopped by the test that started it.

``ray.cluster_utils.Cluster`` starts every node's processes as children of the test process and
``shutdown()`` / ``remove_node()`` stop exactly those (never ``ray stop``).  Nodes can be given a
broken environment: ``broken_env(tmp)`` (``import autorobotist`` fails in its workers) or
``stale_env(tmp)`` (a copy of the package with one changed line: another code hash).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import autorobotist

SRC = Path(autorobotist.__file__).resolve().parent


def broken_env(tmp: Path) -> dict[str, str]:
    """Env of a node whose Python cannot import the package (a shadowing ``autorobotist`` that raises)."""
    pkg = tmp / "broken" / "autorobotist"
    pkg.mkdir(parents=True, exist_ok=True)
    (pkg / "__init__.py").write_text("raise ModuleNotFoundError(\"No module named 'autorobotist'\")\n")
    return {"PYTHONPATH": str(tmp / "broken")}


def stale_env(tmp: Path) -> dict[str, str]:
    """Env of a node that runs a stale copy of the code (same version, one changed line)."""
    dest = tmp / "stale" / "autorobotist"
    if not dest.exists():
        shutil.copytree(SRC, dest, ignore=shutil.ignore_patterns("__pycache__"))
        f = dest / "design" / "body.py"
        f.write_text(f.read_text() + "\n# a stale copy\n")
    return {"PYTHONPATH": str(tmp / "stale")}


@contextlib.contextmanager
def local_cluster(head_cpus: int = 0) -> Iterator[object]:
    """A ``ray.cluster_utils.Cluster`` (head with ``head_cpus``) in a fresh short temp dir; shut down after."""
    from ray.cluster_utils import Cluster

    temp = tempfile.mkdtemp(prefix="arc", dir="/tmp")  # short: Ray's unix sockets live under it
    niceness = "RAY_worker_niceness"  # Ray's spelling
    old = os.environ.get(niceness)
    os.environ[niceness] = "0"
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": head_cpus, "temp_dir": temp,
                                                            "include_dashboard": False})
    try:
        yield cluster
    finally:
        import ray

        with contextlib.suppress(Exception):
            ray.shutdown()
        cluster.shutdown()
        if old is None:
            os.environ.pop(niceness, None)
        else:
            os.environ[niceness] = old
        shutil.rmtree(temp, ignore_errors=True)
