"""The upsampling control of Table 2 as a run: the source elite tiled 2×2 (5×5 → 10×10), evaluated
under the source's protocol and seed, stored as a run of its own (method ``upsample``) so
``compare``, ``show`` and reports treat it like any other run."""

from __future__ import annotations

from pathlib import Path

from autorobotist.run.config import RunConfig
from autorobotist.run.runner import RunOutcome, start_run
from autorobotist.run.transfer import TransferError, source_elites
from autorobotist.store.run import RunStore


def upsample_run(src: str | Path, out: str | Path, *, size: int = 10, top: int = 1, executor=None,
                 cache=None, progress: bool = False, workers: int | None = None,
                 keep_policies: str = "none") -> RunOutcome:
    """Evaluate the ``top`` best bodies of run ``src`` tiled to ``size`` as a new run in ``out``
    (``keep_policies`` as in :func:`~autorobotist.run.runner.start_run`)."""
    with RunStore.open(src, readonly=True) as s:
        cfg = s.config
    if not cfg:
        raise TransferError(f"{src} has no configuration")
    if int(cfg["size"]) >= size:
        raise TransferError(f"{src} is {cfg['size']}x{cfg['size']}: upsampling goes to a larger grid than {size}")
    elites = source_elites(src, top)
    if not elites:
        raise TransferError(f"{src} has no successfully evaluated body to upsample")
    rc = RunConfig(cfg["task"], size, "upsample", len(elites), cfg["protocol"], cfg["protocol_params"],
                   int(cfg.get("seed", 0)), pop_size=max(2, len(elites)),
                   options={"source": str(src), "source_method": cfg.get("method"), "source_elites": elites})
    return start_run(rc, out, executor=executor, cache=cache, progress=progress, workers=workers,
                     keep_policies=keep_policies)
