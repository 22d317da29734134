"""Fitness protocols: how a controller is obtained for a body and how fitness is measured.

A protocol is a small object built from a dict of parameters; ``evaluate`` is deterministic given
(body, task, size, seed).  Protocols are listed by name in :data:`autorobotist.evaluation.protocols.PROTOCOLS`.
"""

from __future__ import annotations

import dataclasses
import platform
from dataclasses import dataclass, field
from typing import Any, ClassVar

from autorobotist.design.body import Body


@dataclass
class Outcome:
    """What a protocol returns: the fitness and a JSON-able record of how it was obtained."""

    fitness: float
    env_steps: int = 0
    details: dict[str, Any] = field(default_factory=dict)
    artifacts: dict[str, bytes] = field(default_factory=dict)
    """Binary by-products a caller may keep (e.g. ``"policy"``: a trained controller); never part of
    ``details`` or of the cache key."""


class FitnessProtocol:
    """Base class. Subclasses declare a ``Config`` dataclass and implement :meth:`evaluate`."""

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    """What the protocol's number is, in one line (shown by ``tasks --protocols``)."""
    Config: ClassVar[type] = object
    version: ClassVar[int] = 1
    """The recipe's version.  Above 1 it is part of :meth:`params` (so of every cache key and record) as
    ``"version"``; a parameter record of another version is refused by :meth:`from_params` (parameters
    without a version, as a user writes them, mean the current one)."""

    def __init__(self, config: Any):
        self.config = config

    @classmethod
    def from_params(cls, params: dict[str, Any] | None = None) -> FitnessProtocol:
        params = dict(params or {})
        recorded = params.pop("version", cls.version)  # user-supplied parameters carry no version
        if recorded != cls.version:
            raise ValueError(
                f"protocol {cls.name!r} is at version {cls.version}; these parameters were recorded under "
                f"version {recorded!r}, whose recipe no longer exists: start a new run (or evaluation) instead"
            )
        known = {f.name for f in dataclasses.fields(cls.Config)}
        unknown = sorted(set(params) - known)
        if unknown:
            raise ValueError(
                f"protocol {cls.name!r} has no parameter(s) {unknown}; known: {sorted(known)}"
            )
        return cls(cls.Config(**params))

    def params(self) -> dict[str, Any]:
        """All parameters, defaults included, and the version above 1 (part of every cache key and record)."""
        out = dataclasses.asdict(self.config)
        if self.version != 1:
            out["version"] = self.version
        return out

    def evaluate(self, body: Body, task: str, size: int, seed: int) -> Outcome:
        raise NotImplementedError

    def record(self, seed: int) -> dict[str, Any]:
        """What reproduces an evaluation, for ``Outcome.details``: protocol, params, seed, versions."""
        return {"protocol": self.name, "params": self.params(), "seed": seed, "versions": self.versions()}

    @staticmethod
    def versions() -> dict[str, str]:
        """Library versions that affect the fitness, recorded with every result."""
        import gymnasium
        import numpy

        import autorobotist

        out = {
            "python": platform.python_version(),
            "numpy": numpy.__version__,
            "gymnasium": gymnasium.__version__,
            "autorobotist": autorobotist.__version__,
        }
        try:
            from importlib.metadata import version

            out["evogym"] = version("evogym")
        except Exception:  # pragma: no cover - evogym is always installed by setup
            out["evogym"] = "unknown"
        from autorobotist.evaluation.simulator import simulator_build

        out["simulator"] = simulator_build()  # "fast-static-<hash>" or "stock"
        return out
