"""The patched ("fast-static") EvoGym simulator against the stock build, bit for bit.

Each build runs in its own process (``AUTOROBOTIST_SIMULATOR=stock|patched``); both come from the same
sdist, built by scripts/setup.sh.  Also: the build id is recorded and is part of the cache key.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autorobotist.design import Body
from autorobotist.evaluation import cache as cache_module
from autorobotist.evaluation.cache import EvalCache, cache_key
from autorobotist.evaluation.protocols.base import FitnessProtocol
from autorobotist.evaluation.simulator import (
    helpers_build,
    requested,
    simulator_build,
    simulator_versions,
    stock_available,
)
from autorobotist.evaluation.types import EvalJob, EvalResult
from autorobotist.tasks import SIZES, TASKS

needs_stock = pytest.mark.skipif(
    not stock_available(),
    reason="stock simulator build absent (scripts/setup.sh ships it as evogym/stock_simulator/)",
)

SRC = str(Path(__file__).resolve().parents[2] / "src")


def _spawn(build: str, args: list[str]) -> subprocess.Popen:
    env = dict(os.environ, AUTOROBOTIST_SIMULATOR=build, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, *args], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _both(args_for) -> dict[str, str]:
    """Run the stock and the patched process side by side; their stdout by build."""
    procs = {build: _spawn(build, args_for(build)) for build in ("stock", "patched")}
    out = {}
    for build, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=600)
        assert proc.returncode == 0, f"{build} run failed:\n{stderr[-3000:]}"
        out[build] = stdout
    return out


@pytest.fixture(scope="module")
def traces(tmp_path_factory) -> dict[str, dict[str, np.ndarray]]:
    tmp = tmp_path_factory.mktemp("sim-trace")
    steps = os.environ.get("AUTOROBOTIST_SIM_TEST_STEPS", "200")
    _both(lambda b: ["-m", "autorobotist.evaluation.sim_trace", str(tmp / f"{b}.npz"),
                     "--steps", steps, "--bodies", "2", "--seed", "7"])
    return {b: dict(np.load(tmp / f"{b}.npz")) for b in ("stock", "patched")}


@needs_stock
def test_every_task_and_size_is_bit_identical_to_stock(traces):
    stock, patched = traces["stock"], traces["patched"]
    assert str(stock.pop("simulator")) == "stock"
    assert str(patched.pop("simulator")).startswith("fast-static-")
    assert stock.keys() == patched.keys()
    covered = {tuple(k.split("/")[:2]) for k in stock}
    assert covered == {(t, str(s)) for t in TASKS for s in SIZES}
    differing = [k for k in stock if stock[k].shape != patched[k].shape or stock[k].tobytes() != patched[k].tobytes()]
    assert differing == []
    # the trajectories are real motion, not a frozen world
    for task in TASKS:
        assert np.abs(np.diff(stock[f"{task}/5/0/pos"], axis=0)).max() > 0


@needs_stock
def test_moved_world_and_revert_are_bit_identical_to_stock(tmp_path):
    """translate_object on the static objects, then a reset (revert): the cached static state is refreshed."""
    _both(lambda b: ["-m", "autorobotist.evaluation.sim_trace", str(tmp_path / f"{b}.npz"),
                     "--steps", "90", "--bodies", "1", "--sizes", "5", "--seed", "11", "--perturb"])
    stock, patched = (dict(np.load(tmp_path / f"{b}.npz")) for b in ("stock", "patched"))
    stock.pop("simulator"), patched.pop("simulator")
    assert stock.keys() == patched.keys() and len(stock) == 5 * len(TASKS)
    assert [k for k in stock if stock[k].tobytes() != patched[k].tobytes()] == []
    walker = stock["Walker-v0/5/0/pos"]
    assert walker[31, 1].min() < walker[29, 1].min()  # the ground moved down at step 30


FITNESS = """
import json, sys
from autorobotist.design import Body
from autorobotist.evaluation.protocols import make_protocol
body = Body([[3, 3, 3, 3, 3], [3, 3, 3, 3, 3], [3, 3, 0, 3, 3], [3, 3, 0, 3, 3], [3, 3, 0, 3, 3]])
name, params, task = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3]
out = make_protocol(name, params).evaluate(body, task, 5, 3)
def timing(k):  # measured durations differ between the builds
    return k.endswith("_s") or any(w in k for w in ("time", "cpu", "wall", "sps", "per_s"))
d = {k: v for k, v in out.details.items() if not timing(k) and k != "versions"}
print(json.dumps({"fitness": out.fitness, "env_steps": out.env_steps, "details": d,
                  "simulator": out.details.get("versions", {}).get("simulator")}, sort_keys=True, default=str))
"""


@needs_stock
@pytest.mark.parametrize(
    "protocol,params,task",
    [
        ("ppo-short", {"total_timesteps": 2048, "eval_interval": 2}, "Walker-v0"),
        ("open-loop", {"n_random": 2, "cem_iterations": 1, "cem_population": 3, "cem_elites": 1,
                       "screen_steps": 30, "n_final": 1, "episode_steps": 100}, "Carrier-v0"),
    ],
)
def test_fitness_is_identical_on_both_builds(protocol, params, task):
    out = _both(lambda b: ["-c", FITNESS, protocol, json.dumps(params), task])
    stock, patched = (json.loads(out[b].strip().splitlines()[-1]) for b in ("stock", "patched"))
    assert stock["simulator"] == "stock" and patched["simulator"].startswith("fast-static-")
    assert stock["fitness"] == patched["fitness"]
    differing = sorted(k for k in stock["details"].keys() | patched["details"].keys()
                       if stock["details"].get(k) != patched["details"].get(k))
    assert differing == []
    assert stock["env_steps"] > 0


def test_build_is_recorded_and_keys_the_cache(tmp_path, monkeypatch):
    assert FitnessProtocol.versions()["simulator"] == simulator_build()
    from autorobotist.evaluation.simulator import simulator_versions

    assert FitnessProtocol.versions()["simulator_helpers"] == simulator_versions()["simulator_helpers"]
    job = EvalJob(Body([[3, 3], [3, 3]]), "Walker-v0", 5, "debug", {}, 0)
    monkeypatch.setattr(cache_module, "simulator_build", lambda: "stock")
    stock_key = cache_key(job)
    cache = EvalCache(tmp_path / "c.sqlite")
    cache.put(EvalResult(job, 1.5, None, 0.1))
    assert cache.get(job) is not None
    monkeypatch.setattr(cache_module, "simulator_build", lambda: "fast-static-0123")
    assert cache_key(job) != stock_key
    assert cache.get(job) is None  # a stock result is never served to a patched run


def test_bad_simulator_choice_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("AUTOROBOTIST_SIMULATOR", "fastest")
    with pytest.raises(ValueError, match="AUTOROBOTIST_SIMULATOR must be one of"):
        requested()
    env = dict(os.environ, AUTOROBOTIST_SIMULATOR="fastest")
    proc = subprocess.run([sys.executable, "-c", "import evogym"], env=env, capture_output=True, text=True)
    if stock_available():  # the patched evogym checks the variable on import
        assert proc.returncode != 0 and "AUTOROBOTIST_SIMULATOR must be 'patched' or 'stock'" in proc.stderr


def _patch_script(directory: Path | None = None):
    """scripts/evogym_patch/apply.py as a module; from ``directory`` (a copy of the patch) when given,
    so that its ids hash that copy's sources."""
    import importlib.util

    path = (directory or Path(__file__).resolve().parents[2] / "scripts" / "evogym_patch") / "apply.py"
    spec = importlib.util.spec_from_file_location(f"evogym_patch_apply_{abs(hash(str(path)))}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_physics_id_names_the_physics_and_the_patch_id_the_wheel():
    apply = _patch_script()
    assert apply.simulator_build() == "fast-static-" + apply.physics_digest()[:12]
    assert apply.helpers_build().startswith("helpers-")
    assert apply.patch_id() == apply.simulator_build() + "+" + apply.helpers_build()
    import evogym.simulator_cpp as cpp

    if getattr(cpp, "AUTOROBOTIST_PATCH_ID", None) is not None:  # the patched build (not stock) is loaded
        assert cpp.AUTOROBOTIST_SIMULATOR_BUILD == apply.simulator_build() == simulator_build()
        assert apply.patch_id() == cpp.AUTOROBOTIST_PATCH_ID, "the installed evogym is stale: run scripts/setup.sh"
        assert cpp.AUTOROBOTIST_HELPERS_ID == apply.helpers_build() == helpers_build()


def _edited_patch(tmp_path: Path, name: str) -> Path:
    """A copy of scripts/evogym_patch with one more line (a C++ comment) at the end of ``name``."""
    import shutil

    src = Path(__file__).resolve().parents[2] / "scripts" / "evogym_patch"
    dst = tmp_path / f"patch-{name}"
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("__pycache__"))
    with (dst / name).open("a") as f:
        f.write("// an edit\n")
    return dst


@pytest.mark.parametrize("helper", ["FusedStep.cpp", "Normalize.cpp"])
def test_a_helper_edit_changes_the_helpers_id_but_not_the_cache_key(tmp_path, monkeypatch, helper):
    here, edited = _patch_script(), _patch_script(_edited_patch(tmp_path, helper))
    assert edited.helpers_build() != here.helpers_build()
    assert edited.patch_id() != here.patch_id()  # setup.sh builds and installs a new wheel
    assert edited.simulator_build() == here.simulator_build()
    job = EvalJob(Body([[3, 3], [3, 3]]), "Walker-v0", 5, "debug", {}, 0)
    monkeypatch.setattr(cache_module, "simulator_build", here.simulator_build)
    key = cache_key(job)
    cache = EvalCache(tmp_path / "c.sqlite")
    cache.put(EvalResult(job, 1.5, None, 0.1))
    monkeypatch.setattr(cache_module, "simulator_build", edited.simulator_build)
    assert cache_key(job) == key
    hit = cache.get(job)
    assert hit is not None and hit.fitness == 1.5


def test_a_physics_edit_changes_the_cache_key(tmp_path, monkeypatch):
    here, edited = _patch_script(), _patch_script(_edited_patch(tmp_path, "FastStatic.cpp"))
    assert edited.simulator_build() != here.simulator_build()
    assert edited.helpers_build() == here.helpers_build()
    job = EvalJob(Body([[3, 3], [3, 3]]), "Walker-v0", 5, "debug", {}, 0)
    monkeypatch.setattr(cache_module, "simulator_build", here.simulator_build)
    key = cache_key(job)
    cache = EvalCache(tmp_path / "c.sqlite")
    cache.put(EvalResult(job, 1.5, None, 0.1))
    monkeypatch.setattr(cache_module, "simulator_build", edited.simulator_build)
    assert cache_key(job) != key
    assert cache.get(job) is None
    # a hook that apply.py writes into EvoGym is physics too
    monkeypatch.setattr(here, "PATCHED_STEP", here.PATCHED_STEP + "\n")
    assert here.simulator_build() != _patch_script().simulator_build()


def test_both_ids_are_in_the_versions_record():
    versions = simulator_versions()
    assert versions == {"simulator": simulator_build(), "simulator_helpers": helpers_build()}
    if simulator_build() == "stock":
        assert versions["simulator_helpers"] == "none"
    else:
        assert versions["simulator_helpers"].startswith("helpers-")
