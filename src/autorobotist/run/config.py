"""A run's configuration (frozen) and the services handed to its searcher."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

from autorobotist.llm.base import LLMBackend
from autorobotist.run.loop import EvalSettings
from autorobotist.run.rung import check_rung_screen


@dataclass(frozen=True)
class RunConfig:
    """Everything that determines a run's results (workers and executor do not).

    Frozen: a changed copy is made with :meth:`with_` (``dataclasses.replace``).
    """

    task: str
    """Canonical task name, e.g. ``Walker-v0``."""
    size: int
    """Grid side n (5 or 10)."""
    method: str
    """Searcher name in :data:`autorobotist.run.searchers.SEARCHERS` (``ga``, ``auto``, ``upsample``)."""
    budget: int
    """Number of unique evaluated bodies."""
    protocol: str
    """Fitness protocol name."""
    protocol_params: dict[str, Any]
    """The protocol's full parameters."""
    seed: int = 0
    """Seeds the searcher's RNG and every evaluation."""
    pop_size: int = 25
    """Bodies per generation."""
    options: dict[str, Any] = field(default_factory=dict)
    """Method-specific options (e.g. the agent's ablation switches and LLM backend spec); a name the
    method does not know is an error naming the known ones."""
    rung_screen: dict[str, int] | None = None
    """``{"steps": R, "keep": k}``: every body of a generation is trained to R env steps and only the best k
    to the full budget (:mod:`autorobotist.run.rung`); None (the default): no screen.  Checked on
    construction (a one-line :class:`~autorobotist.run.rung.RungScreenError`)."""

    def __post_init__(self) -> None:
        check_rung_screen(self.rung_screen, self.protocol, self.protocol_params, self.pop_size)

    def to_dict(self) -> dict[str, Any]:
        """The configuration as stored; ``rung_screen`` only when set (an unscreened run's record is unchanged)."""
        d = asdict(self)
        if d["rung_screen"] is None:
            del d["rung_screen"]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunConfig:
        known = {k: d[k] for k in cls.__dataclass_fields__ if k in d}
        return cls(**known)

    def with_(self, **changes: Any) -> RunConfig:
        """A copy with ``changes`` applied."""
        return replace(self, **changes)

    def settings(self) -> EvalSettings:
        rung = check_rung_screen(self.rung_screen, self.protocol, self.protocol_params, self.pop_size)
        return EvalSettings(self.task, self.size, self.protocol, self.protocol_params, self.seed, rung)


@dataclass
class RunContext:
    """Services injected into searcher builders (the agent needs an LLM backend)."""

    llm: LLMBackend | None = None
    """The LLM backend of an ``auto`` run (None: built from ``options["llm"]`` by :mod:`autorobotist.run.services`)."""
