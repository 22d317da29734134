"""The CLI on Ray: an unreachable cluster is a quick error, SIGTERM is the pool's, a dying cluster a summary.

Each test that needs a cluster starts its own (``ray.cluster_utils.Cluster`` in its own temp dir, or
the CLI's own local runtime) and stops only that; never ``ray stop``.
"""

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")

SRC = Path(__file__).resolve().parents[2] / "src"
TINY = ("name: tiny\nprotocol: debug\nparams: {delay_s: 0.3}\nseeds: 1\nbudgets: 100\ntasks: [Walker-v0]\n"
        "sizes: [5]\nvariants: [{name: ga, method: ga}]\ntable: variants\n")


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "autorobotist.cli.main", *args]


def env() -> dict[str, str]:
    e = {**os.environ, "PYTHONPATH": str(SRC)}
    e.pop("RAY_ADDRESS", None)
    return e


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed again on exit: nothing listens there


def test_unreachable_cluster_is_a_clear_error_within_60_s(tmp_path):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    t0 = time.monotonic()
    out = subprocess.run(cli("experiment", str(cfg), "--out", str(tmp_path / "x"), "--executor", "ray",
                             "--ray-address", f"127.0.0.1:{closed_port()}", "--quiet", "--no-cache"),
                         capture_output=True, text=True, timeout=60, env=env())
    assert time.monotonic() - t0 < 60
    assert out.returncode == 2, out.stderr[-2000:]
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("autorobotist: error: cannot reach the Ray cluster at 127.0.0.1:"), last


@pytest.mark.slow
def test_sigterm_on_ray_exits_143_with_one_line(tmp_path):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    p = subprocess.Popen(cli("experiment", str(cfg), "--out", str(tmp_path / "x"), "--executor", "ray",
                             "--workers", "1", "--heartbeat", "1", "--no-cache"),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env())
    try:
        assert p.stderr is not None
        for line in p.stderr:
            if "evaluations this session" in line:
                break
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 143, err[-3000:]
    assert err.strip().splitlines()[-1] == "autorobotist: terminated"
    assert "Traceback" not in err and "*** SIGTERM" not in err


@pytest.mark.slow
def test_a_cluster_dying_mid_run_gives_a_summary_not_a_bare_exit(tmp_path):
    """The driver notices the lost cluster itself and stops with the summary, never Ray's own end of a
    driver whose GCS is gone.  The driver is given Ray's GCS reconnect timeout at 1 s, the race a loaded
    machine loses against Ray's default 60 s, made certain: the executor raises it for the driver
    (``DRIVER_GCS_RECONNECT_S``), so the outcome depends on states, not on how fast this machine is."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "evaluation"))
    from ray_cluster_util import local_cluster

    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    out_dir = tmp_path / "x"
    with local_cluster(head_cpus=1) as c:
        p = subprocess.Popen(cli("experiment", str(cfg), "--out", str(out_dir), "--executor", "ray",
                                 "--ray-address", c.address, "--heartbeat", "1", "--no-cache"),
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             env={**env(), "RAY_gcs_rpc_server_reconnect_timeout_s": "1"})
        lines: list[str] = []
        try:
            assert p.stdout is not None
            for line in p.stdout:  # evaluations are running: the heartbeat counts them
                lines.append(line)
                if "evaluations this session" in line:
                    break
            assert p.poll() is None, "".join(lines)[-3000:]
            c.shutdown()  # the whole cluster dies mid-run
            rest, _ = p.communicate(timeout=600)  # only a guard against a hang: the outcome is the states below
        finally:
            if p.poll() is None:
                p.kill()
    text = "".join(lines) + rest
    assert p.returncode == 1, text[-3000:]
    assert "RayClusterError: the Ray cluster is gone" in text, text[-3000:]
    assert "Failed to connect to GCS" not in text and "*** " not in text  # nothing of Ray's own end
    assert text.strip().splitlines()[-1].endswith("run the same command again to resume them"), text[-3000:]
    assert (out_dir / "runs.csv").exists() and (out_dir / "variants.md").exists()
    assert "interrupted" in (out_dir / "runs.csv").read_text()  # the run's status says why it stopped


RAY_LINE = re.compile(r"\(raylet\)|\[state-dump\]|^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3}\s|rpc_client|core_worker"
                      r"|absl|\*\*\* |worker\.py:\d+")
"""A line written by Ray itself (its Python logger, its C++ core, a raylet's message relayed to the driver)."""


@pytest.mark.slow
def test_a_killed_worker_raylet_leaves_the_terminal_to_our_lines(tmp_path):
    """Ray's own lines (~45 of them: "(raylet) Raylet is terminated ..." and a state dump, when a node's
    raylet is killed) go to the file that one line of ours names, not to the driver's stderr or stdout."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "evaluation"))
    from ray_cluster_util import local_cluster

    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY.replace("budgets: 100", "budgets: 150"))
    with local_cluster(head_cpus=1) as c:
        extra = c.add_node(num_cpus=1)
        p = subprocess.Popen(cli("experiment", str(cfg), "--out", str(tmp_path / "x"), "--executor", "ray",
                                 "--ray-address", c.address, "--heartbeat", "1", "--no-cache"),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env())
        err: list[str] = []
        try:
            assert p.stderr is not None

            def read_until(what: str) -> None:
                for line in p.stderr:
                    err.append(line)
                    if what in line:
                        return
                raise AssertionError(f"the driver ended before {what!r}: " + "".join(err)[-3000:])

            read_until("evaluations this session")  # evaluations run on both nodes
            notice = [ln for ln in err if ln.startswith("ray: Ray's own messages go to ")]
            assert len(notice) == 1, "".join(err)
            ray_log = Path(notice[0].split(" go to ", 1)[1].strip())
            c.remove_node(extra, allow_graceful=False)  # the worker node's raylet is killed mid-run
            read_until("left the cluster")
            deadline = time.monotonic() + 300  # a guard only: the run goes on for its budget meanwhile
            while "(raylet)" not in (ray_log.read_text() if ray_log.exists() else "") and p.poll() is None \
                    and time.monotonic() < deadline:
                time.sleep(0.5)
            out, rest = p.communicate(timeout=600)
            logged = ray_log.read_text()  # in the cluster's temp dir: read before it is removed
        finally:
            if p.poll() is None:
                p.kill()
    err_text = "".join(err) + rest
    assert p.returncode == 0, err_text[-3000:]
    assert "(raylet)" in logged  # Ray's message about the killed raylet arrived, and went to the file
    assert "Connecting to existing Ray cluster" in logged  # and so did Ray's own lines of ray.init
    ray_lines = [ln for ln in (err_text + out).splitlines() if RAY_LINE.search(ln)]
    assert ray_lines == [], "\n".join(ray_lines[:20])
