"""``debug``: an instant, simulator-free pseudo-fitness for testing engines and search bookkeeping.

It is **not** a fitness of the robot.  ``fitness`` = a fixed weighted count of voxel types plus a
small deterministic hash term, so different bodies get different, reproducible values.  Failure
modes can be triggered to test crash isolation: ``fail`` = "raise", "segfault", "hang" or "exit",
applied to bodies whose hash starts with ``fail_prefix`` ("" = every body).
"""

from __future__ import annotations

import ctypes
import math
import os
import time
from dataclasses import dataclass

from autorobotist.design.body import Body
from autorobotist.evaluation.protocols.base import FitnessProtocol, Outcome

#: The failure modes of ``fail`` ("" = none).
FAILURES = ("", "raise", "segfault", "hang", "exit")


@dataclass
class DebugConfig:
    fail: str = ""
    """Failure to trigger: "", "raise", "segfault", "hang" or "exit"."""
    fail_prefix: str = ""
    """Only bodies whose hash starts with this prefix fail ("" = all)."""
    delay_s: float = 0.0
    """Sleep this long per evaluation (to exercise timeouts and progress displays)."""

    def __post_init__(self) -> None:
        if self.fail not in FAILURES:
            raise ValueError(f"debug: fail must be one of {list(FAILURES)}, got {self.fail!r}")
        if not (isinstance(self.delay_s, (int, float)) and math.isfinite(self.delay_s) and self.delay_s >= 0):
            raise ValueError(f"debug: delay_s must be a finite number >= 0, got {self.delay_s!r}")


class DebugProtocol(FitnessProtocol):
    name = "debug"
    summary = "instant pseudo-fitness from voxel counts, for bookkeeping tests: NOT a fitness"
    Config = DebugConfig

    def evaluate(self, body: Body, task: str, size: int, seed: int) -> Outcome:
        cfg: DebugConfig = self.config
        if cfg.delay_s:
            time.sleep(cfg.delay_s)
        if cfg.fail and body.hash.startswith(cfg.fail_prefix):
            if cfg.fail == "raise":
                raise RuntimeError(f"debug protocol: requested failure for body {body.hash}")
            if cfg.fail == "segfault":
                ctypes.string_at(0)  # dereference NULL: the process dies with SIGSEGV
            if cfg.fail == "hang":
                time.sleep(3600)
            if cfg.fail == "exit":
                os._exit(3)
            raise ValueError(f"unknown debug failure mode {cfg.fail!r}")
        c = body.counts()
        base = 1.0 * c["h_act"] + 0.8 * c["v_act"] + 0.3 * c["rigid"] + 0.2 * c["soft"]
        noise = (int(body.hash[:8], 16) % 1000) / 1000.0
        return Outcome(base + noise + 0.001 * (seed % 7), 0, {"protocol": "debug", "seed": seed})
