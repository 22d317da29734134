"""Which EvoGym simulator build this process runs: the patched "fast-static" build or stock.

``scripts/setup.sh`` installs EvoGym built from the sdist with ``scripts/evogym_patch`` (a
simulator that skips the work on static objects: bit-identical to stock, several times faster; see
``docs/simulator.md``).  That evogym also ships the unpatched extension, and the environment
variable ``AUTOROBOTIST_SIMULATOR=patched|stock`` (read when evogym is first imported; default
``patched``) selects one per process.  Worker processes inherit it.

The build id (``"fast-static-<hash>"`` or ``"stock"``) is recorded with every evaluation
(``FitnessProtocol.versions()["simulator"]``) and is part of the evaluation-cache key, so a stock
result is never served as a patched one or vice versa.
"""

from __future__ import annotations

import functools
import importlib.util
import os
from pathlib import Path

ENV_VAR = "AUTOROBOTIST_SIMULATOR"
CHOICES = ("patched", "stock")
STOCK = "stock"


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
