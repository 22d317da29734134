"""docs/cluster.md §1 and §3, followed literally on this machine: build the wheel set, install it into a
fresh venv, start a one-node Ray cluster from that venv and check it with ``autorobotist doctor``.

Slow (a fresh venv with torch and Ray: minutes), so it runs only when selected with ``-m cluster_install``
(``make test-cluster``) and is skipped by ``make test``.  It needs the wheels of every pinned package
from pip's configured indexes (PyPI or a mirror, plus ``find-links``); the PyTorch CPU index that §1 adds
with ``--extra-index-url`` is used only where ``CLUSTER_TEST_TORCH_INDEX`` names it (a machine whose pip
already finds the ``+cpu`` torch wheel needs no second index).  The cluster is this test's own (its own
temp dir and port, ``ray start --block`` in a process group of its own, stopped by that group's id);
never ``ray stop``.
"""

from __future__ import annotations

import contextlib
import os
import platform
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.cluster_install

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def _only_when_selected(request):
    if "cluster_install" not in (request.config.getoption("markexpr") or ""):
        pytest.skip("builds the wheel set and a fresh venv (half an hour under load): run it with `make test-cluster`")


def clean_env(**extra: str) -> dict[str, str]:
    """This environment without the checkout's venv and sources: the fresh venv must stand alone."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "VIRTUAL_ENV", "RAY_ADDRESS", "PYTHONHOME")}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep) if ".venv" not in p)
    return {**env, **extra}


def run(cmd: list[str], timeout: float, **kw) -> subprocess.CompletedProcess[str]:
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)
    assert out.returncode == 0, f"{' '.join(cmd)} -> {out.returncode}\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(3600)  # a fresh venv with torch and Ray: 10 minutes, over 30 on a loaded machine
def test_the_documented_wheel_set_installs_and_doctor_finds_the_node_fit(tmp_path):
    wheels = tmp_path / "wheels"
    # §1: bash scripts/cluster_wheels.sh (OUT: where the set goes; .cache/wheels/cluster by default)
    run(["bash", "scripts/cluster_wheels.sh"], 900, cwd=ROOT, env={**os.environ, "OUT": str(wheels)})
    names = sorted(p.name for p in wheels.iterdir())
    assert any(re.fullmatch(r"autorobotist-.+\.whl", n) for n in names), names
    assert any(re.fullmatch(r"evogym-.+\.whl", n) for n in names), names
    reqs = (wheels / "requirements.txt").read_text().splitlines()
    pinned = {ln.split("==")[0].lower() for ln in reqs if "==" in ln}
    assert {"numpy", "torch", "ray", "setuptools", "gymnasium"} <= pinned, sorted(pinned)
    assert not pinned & {"autorobotist", "evogym", "pip"}
    version = (wheels / "python-version.txt").read_text().strip()
    assert version == platform.python_version()  # the nodes must run exactly the driver's Python

    # §1 on a node: a venv of exactly that Python, the pinned requirements, then the wheels with --no-deps
    venv = tmp_path / "ar"
    run([sys.executable, "-m", "venv", str(venv)], 300, env=clean_env())
    vbin = venv / "bin"
    index = os.environ.get("CLUSTER_TEST_TORCH_INDEX")
    run([str(vbin / "pip"), "install", "-q", *(["--extra-index-url", index] if index else []),
         "-r", str(wheels / "requirements.txt")], 1800, env=clean_env())
    run([str(vbin / "pip"), "install", "-q", "--no-deps", "--force-reinstall",
         *[str(p) for p in sorted(wheels.glob("*.whl"))]], 900, env=clean_env())
    where = run([str(vbin / "python"), "-c", "import autorobotist, sys; print(autorobotist.__file__, sys.version)"],
                120, cwd=tmp_path, env=clean_env())
    assert str(venv) in where.stdout and str(ROOT / "src") not in where.stdout, where.stdout  # the wheel's
    assert where.stdout.split()[1] == version

    # §2-§3: a head started from that venv (the one node: 1 CPU), then doctor against it
    temp = tempfile.mkdtemp(prefix="arw", dir="/tmp")  # short: Ray's unix sockets live under it
    port = free_port()
    head = subprocess.Popen([str(vbin / "ray"), "start", "--head", "--block", f"--port={port}",
                             "--node-ip-address=127.0.0.1", "--num-cpus=1", "--include-dashboard=false",
                             "--disable-usage-stats", f"--temp-dir={temp}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
                            env=clean_env(RAY_worker_niceness="0"), start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and head.poll() is None:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=2):
                break
            time.sleep(1)
        assert head.poll() is None, head.stdout.read() if head.stdout else ""
        doctor = subprocess.run([str(vbin / "autorobotist"), "doctor", "--ray-address", f"127.0.0.1:{port}",
                                 "--wait", "300"], capture_output=True, text=True, timeout=900, cwd=tmp_path,
                                env=clean_env())
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(head.pid, signal.SIGTERM)  # the head's own group: what this test started, nothing else
        try:
            head.wait(60)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(head.pid, signal.SIGKILL)
            head.wait(30)
    text = doctor.stdout + doctor.stderr
    assert doctor.returncode == 0, text[-4000:]
    assert "check evaluation ok" in text
    assert re.search(r"node \S+ \([0-9a-f]{8}\): 1 CPUs.*, fit, 1 slots", text), text[-4000:]  # Ray names its IP
    assert "1 of 1 nodes fit: 1 evaluation slots" in text, text[-4000:]
