"""Fitness protocols: how a controller is obtained for a body and how fitness is measured.

A protocol is a small object built from a dict of parameters; ``evaluate`` is deterministic given
(body, task, size, seed).  Protocols are listed by name in :data:`autorobotist.evaluation.protocols.PROTOCOLS`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import platform
import types
import typing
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
    multi_core: ClassVar[bool] = False
    """Whether an evaluation uses several cores when it may (:attr:`cores` > 1); False: one core, whatever
    the executor's cores per evaluation (the others it holds stay idle)."""
    version: ClassVar[int] = 1
    """The recipe's version.  Above 1 it is part of :meth:`params` (so of every cache key and record) as
    ``"version"``; a parameter record of another version is refused by :meth:`from_params` (parameters
    without a version, as a user writes them, mean the current one)."""

    def __init__(self, config: Any):
        self.config = config
        self.cores = 1
        """Cores one evaluation may use: an execution setting, never a parameter (not in :meth:`params`,
        the record or any cache key), because it must not change the fitness; set by the worker from
        :attr:`EvalJob.cores`.  Protocols that cannot use more than one core ignore it."""

    @classmethod
    def from_params(cls, params: dict[str, Any] | None = None) -> FitnessProtocol:
        """Build from ``params``: unknown names, and values that do not fit the field's annotation
        (wrong type, NaN, infinite), raise a one-line ValueError naming the parameter; ranges are
        the ``Config``'s own ``__post_init__`` checks."""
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
        hints = typing.get_type_hints(cls.Config)
        for key, value in params.items():
            problem = _type_problem(value, hints.get(key, Any))
            if problem:
                raise ValueError(f"protocol {cls.name!r}: parameter {key} must be {problem}, got {value!r}")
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
        """What reproduces an evaluation, for ``Outcome.details``: protocol, params, seed, versions, and the
        machine's CPU (:func:`cpu_kind`; not part of the cache key)."""
        return {"protocol": self.name, "params": self.params(), "seed": seed, "versions": self.versions(),
                "cpu": cpu_kind()}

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
        from autorobotist.evaluation.simulator import simulator_versions

        # "simulator": the physics id ("fast-static-<hash>" or "stock", the cache key's part);
        # "simulator_helpers": the id of the extension's non-physics helpers (recorded, never keyed)
        out.update(simulator_versions())
        return out


def cpu_kind() -> str:
    """The CPU model (:func:`cpu_model`) and, where torch is imported, its CPU capability, e.g.
    ``"AMD EPYC (AVX2)"``.  A PPO fitness repeats bit for bit only on the same kind of CPU: the BLAS
    picks other kernels (which round otherwise) on another one."""
    import sys

    if "torch" not in sys.modules:  # not imported here: no PPO ran, and importing it costs seconds
        return cpu_model()
    import torch

    return f"{cpu_model()} ({torch.backends.cpu.get_cpu_capability()})"


@functools.cache
def cpu_model() -> str:
    """``/proc/cpuinfo``'s model name, else the platform's processor string."""
    from pathlib import Path

    model = ""
    with contextlib.suppress(OSError):
        model = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                      if line.startswith("model name")), "")
    return model or platform.processor() or platform.machine() or "unknown CPU"


def _type_problem(value: Any, tp: Any) -> str | None:
    """None when ``value`` fits the annotation ``tp``; else what was expected (for a one-line error).

    Numbers must be finite (NaN and infinities are refused), ``bool`` is not a number, a float
    field takes ints, an int field takes integral floats, tuples/lists take lists of the element type.
    """
    if tp is Any:
        return None
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(tp)
        if value is None and type(None) in options:
            return None
        problems = [_type_problem(value, t) for t in options if t is not type(None)]
        if any(p is None for p in problems):
            return None
        return " or ".join(p for p in problems if p) + (" or null" if type(None) in options else "")
    if origin in (tuple, list):
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        if not isinstance(value, (list, tuple)):
            return "a list" + (f" of {_describe(args[0])}" if args else "")
        for item in value:
            if args and _type_problem(item, args[0]):
                return f"a list of {_describe(args[0])}"
        return None
    if tp is bool:
        return None if isinstance(value, bool) else "true or false"
    if tp is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        return None if ok else "a finite number"
    if tp is int:
        ok = (isinstance(value, int) and not isinstance(value, bool)) or (
            isinstance(value, float) and math.isfinite(value) and value.is_integer())
        return None if ok else "an integer"
    if tp is str:
        return None if isinstance(value, str) else "a string"
    return None


type_problem = _type_problem
"""Public name of :func:`_type_problem`: the same checks for other configurations (the searchers' options)."""


def _describe(tp: Any) -> str:
    return {float: "finite numbers", int: "integers", str: "strings", bool: "booleans"}.get(tp, str(tp))

