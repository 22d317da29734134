"""Patched against stock simulator, bit for bit, per task and size, on bodies and actions other than
test_simulator.py's: every point's position and velocity after every step (so every contact force
of every substep, which moves them), observations, rewards and episode ends.

The bodies are drawn with a seed of their own (3 per size), the actions are seeded uniform random
ones, and episodes that end are reset, so the traces cross resets too.  Each build runs in its own
process (``AUTOROBOTIST_SIMULATOR=stock|patched``), as in test_simulator.py.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autorobotist.evaluation.simulator import stock_available
from autorobotist.tasks import SIZES, TASKS

pytestmark = pytest.mark.skipif(
    not stock_available(),
    reason="stock simulator build absent (scripts/setup.sh ships it as evogym/stock_simulator/)",
)

SRC = str(Path(__file__).resolve().parents[2] / "src")
SEED = 2026
BODIES = 3


@pytest.fixture(scope="module")
def traces(tmp_path_factory) -> dict[str, dict[str, np.ndarray]]:
    tmp = tmp_path_factory.mktemp("sim-traces")
    steps = os.environ.get("AUTOROBOTIST_SIM_TEST_STEPS", "150")
    procs = {}
    for build in ("stock", "patched"):
        env = dict(os.environ, AUTOROBOTIST_SIMULATOR=build,
                   PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
        procs[build] = subprocess.Popen(
            [sys.executable, "-m", "autorobotist.evaluation.sim_trace", str(tmp / f"{build}.npz"), "--steps", steps,
             "--bodies", str(BODIES), "--seed", str(SEED)],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for build, proc in procs.items():
        _, stderr = proc.communicate(timeout=1200)
        assert proc.returncode == 0, f"{build} trace failed:\n{stderr[-3000:]}"
    return {b: dict(np.load(tmp / f"{b}.npz")) for b in ("stock", "patched")}


def test_the_traces_come_from_the_two_builds(traces):
    assert str(traces["stock"]["simulator"]) == "stock"
    assert str(traces["patched"]["simulator"]).startswith("fast-static-")


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("task", TASKS)
def test_task_is_bit_identical_to_stock(traces, task, size):
    stock, patched = traces["stock"], traces["patched"]
    keys = sorted(k for k in stock if k.startswith(f"{task}/{size}/"))
    assert keys == sorted(k for k in patched if k.startswith(f"{task}/{size}/"))
    assert len(keys) == 5 * BODIES  # pos, vel, obs, reward, done per body
    differing = [k for k in keys if stock[k].dtype != patched[k].dtype or stock[k].shape != patched[k].shape
                 or stock[k].tobytes() != patched[k].tobytes()]
    assert differing == []
    for b in range(BODIES):
        pos = stock[f"{task}/{size}/{b}/pos"]
        assert np.abs(np.diff(pos, axis=0)).max() > 0  # the world moves
        assert np.isfinite(pos).all()
