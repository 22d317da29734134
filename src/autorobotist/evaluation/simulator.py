"""Which EvoGym simulator build this process runs: the patched "fast-static" build or stock.

``scripts/setup.sh`` installs EvoGym built from the sdist with ``scripts/evogym_patch`` (a
simulator that skips the work on static objects: bit-identical to stock, several times faster; see
``docs/simulator.md``).  That evogym also ships the unpatched extension, and the environment
variable ``AUTOROBOTIST_SIMULATOR=patched|stock`` (read when evogym is first imported; default
``patched``) selects one per process.  Worker processes inherit it.

Two ids name a build.  The physics id (:func:`simulator_build`, ``"fast-static-<hash>"`` or
``"stock"``) covers only the sources that can change a trajectory; it is recorded with every
evaluation (``FitnessProtocol.versions()["simulator"]``) and is part of the evaluation-cache key, so
a stock result is never served as a patched one or vice versa, and a physics change misses the cache.
The helpers id (:func:`helpers_build`, ``"helpers-<hash>"``, ``"none"`` for stock) covers the code in
the same extension that runs no physics (the fused env step's observation and reward assembly, the
PPO loop's normaliser kernels): it is recorded, never keyed, so changing a helper keeps every cached
result.  :func:`simulator_versions` gives both, for an evaluation record's ``versions``.
"""

from __future__ import annotations

import functools
import importlib.util
import os
from pathlib import Path

ENV_VAR = "AUTOROBOTIST_SIMULATOR"
CHOICES = ("patched", "stock")
STOCK = "stock"
NO_HELPERS = "none"


def requested() -> str:
    """The build asked for by ``$AUTOROBOTIST_SIMULATOR`` (``"patched"`` when unset)."""
    value = os.environ.get(ENV_VAR, "").strip().lower() or "patched"
    if value not in CHOICES:
        raise ValueError(f"{ENV_VAR} must be one of {list(CHOICES)}, got {os.environ[ENV_VAR]!r}")
    return value


@functools.lru_cache(maxsize=1)
def simulator_build() -> str:
    """Build id of the simulator extension this process loads (imports evogym's simulator).

    Raises RuntimeError when the patched build is requested explicitly but only stock is installed.
    """
    want = requested()
    import evogym.simulator_cpp as sim  # evogym/__init__ applies $AUTOROBOTIST_SIMULATOR

    build = str(getattr(sim, "AUTOROBOTIST_SIMULATOR_BUILD", STOCK))
    if want == "patched" and build == STOCK and os.environ.get(ENV_VAR):
        raise RuntimeError(
            f"{ENV_VAR}=patched but the installed evogym has only the stock simulator; run scripts/setup.sh"
        )
    return build


def stock_available() -> bool:
    """Whether ``AUTOROBOTIST_SIMULATOR=stock`` can load a separate stock build (without importing evogym)."""
    spec = importlib.util.find_spec("evogym")
    if spec is None or spec.origin is None:
        return False
    return any((Path(spec.origin).parent / "stock_simulator").glob("simulator_cpp*.so"))


@functools.lru_cache(maxsize=1)
def helpers_build() -> str:
    """Helpers id of the loaded extension (``"helpers-<hash>"``; ``"none"`` for stock, which has none).

    An extension that predates the id's attribute names its helpers in the patch id
    (``<physics id>+<helpers part>``); that part is returned.
    """
    import evogym.simulator_cpp as sim

    helpers = getattr(sim, "AUTOROBOTIST_HELPERS_ID", None)
    if helpers is not None:
        return str(helpers)
    patch = getattr(sim, "AUTOROBOTIST_PATCH_ID", None)
    if patch is None:
        return NO_HELPERS
    return str(patch).partition("+")[2] or NO_HELPERS


def simulator_versions() -> dict[str, str]:
    """Both ids for an evaluation record: ``simulator`` (physics, the cache key's part) and
    ``simulator_helpers`` (no physics, recorded only)."""
    return {"simulator": simulator_build(), "simulator_helpers": helpers_build()}
