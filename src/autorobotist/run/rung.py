"""The rung screen: every body of a generation is trained to a rung of R env steps, only the best k to the full budget.

With a learning-rate schedule that does not depend on the budget (``evogym1``, ``constant``), a
``ppo-short`` run of ``total_timesteps = R`` and otherwise the full protocol's parameters is bit for bit the
first ``R / 512 + 1`` updates of the full run, so a body's rung fitness is the best of the full run's
evaluations up to update ``R / 512``.  A promoted body is then trained with the full protocol from the start
on the same seed: its fitness is bit for bit its unscreened fitness.  A pruned body keeps its rung fitness.
A generation of at most k bodies skips the rung: every body of it would be promoted.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

RUNG_PROTOCOL = "ppo-short"
"""The protocol of every rung evaluation."""
SCREENED_PROTOCOLS = ("paper", "ppo-short")
"""The full protocols a run may screen (the others' shorter runs are no prefix of theirs)."""
PREFIX_SCHEDULES = ("evogym1", "constant")
"""The learning-rate schedules under which a shorter run is an exact prefix of a longer one."""


class RungScreenError(ValueError):
    """A rung screen that cannot be exact for this run (one line, naming what is expected)."""


@dataclass(frozen=True)
class RungScreen:
    """Train every body to ``steps`` env steps (``ppo-short``), then only the best ``keep`` to the full budget."""

    steps: int
    """R: the rung's ``total_timesteps``, a positive multiple of the rollout size below the full budget."""
    keep: int
    """k: bodies per generation promoted to the full budget (the best by rung fitness; ties: earlier)."""

    def to_dict(self) -> dict[str, int]:
        return {"steps": self.steps, "keep": self.keep}

    def params(self, full_params: Mapping[str, Any]) -> dict[str, Any]:
        """The rung job's parameters: the full protocol's with ``total_timesteps = steps``."""
        return {**dict(full_params), "total_timesteps": self.steps}

    def promote(self, fitness: Sequence[float | None]) -> list[int]:
        """Positions of the ``keep`` best rung fitness values (failures never), best first, ties: earlier.

        ``fitness``: shape (n,), one rung value per candidate of the generation (None = failed)."""
        ranked = sorted((i for i, f in enumerate(fitness) if f is not None), key=lambda i: (-fitness[i], i))
        return ranked[: self.keep]


def _int(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise RungScreenError(f"rung_screen {what} must be an integer, got {value!r}")
    return value


def parse_rung_flag(text: str) -> dict[str, int]:
    """``"R:K"`` (``--rung-screen``) as ``{"steps": R, "keep": K}``; a one-line error otherwise."""
    steps, sep, keep = str(text).partition(":")
    if not sep or not steps.strip().isdigit() or not keep.strip().isdigit():
        raise RungScreenError(f"--rung-screen must be R:K (rung env steps : bodies kept, e.g. 51200:5), got {text!r}")
    return {"steps": int(steps), "keep": int(keep)}


def check_rung_screen(value: Any, protocol: str, params: Mapping[str, Any], pop_size: int) -> RungScreen | None:
    """The run's rung screen (None: off), or a :class:`RungScreenError` when it cannot be exact.

    ``value``: ``{"steps": R, "keep": k}`` or None; ``protocol`` / ``params``: the run's full protocol."""
    if value is None:
        return None
    if not isinstance(value, Mapping) or set(value) != {"steps", "keep"}:
        raise RungScreenError(f"rung_screen must be a mapping with exactly the keys steps and keep, got {value!r}")
    steps, keep = _int(value["steps"], "steps"), _int(value["keep"], "keep")
    schedule = params.get("lr_schedule", "evogym1")  # first: paper-decay is refused for its schedule
    if schedule not in PREFIX_SCHEDULES:
        raise RungScreenError(f"rung_screen needs lr_schedule {' or '.join(PREFIX_SCHEDULES)} (a schedule that "
                              f"depends on the budget makes the rung no prefix of the full run), got {schedule!r}")
    if protocol not in SCREENED_PROTOCOLS:
        raise RungScreenError(f"rung_screen needs protocol {' or '.join(SCREENED_PROTOCOLS)} (a rung is a prefix "
                              f"of their training only), got {protocol!r}")
    rollout = int(params.get("n_envs", 4)) * int(params.get("n_steps", 128))
    full = int(params.get("total_timesteps", 0))
    interval = int(params.get("eval_interval", 50))
    if steps < rollout or steps % rollout:
        raise RungScreenError(f"rung_screen steps must be a positive multiple of the rollout size n_envs × n_steps "
                              f"= {rollout}, got {steps}")
    if steps >= full:
        raise RungScreenError(f"rung_screen steps must be below the full budget total_timesteps = {full}, got {steps}")
    if steps // rollout < interval:
        raise RungScreenError(f"rung_screen steps must reach the first scheduled evaluation (update eval_interval = "
                              f"{interval}: at least {interval * rollout} steps), got {steps}")
    if not 1 <= keep < pop_size:
        raise RungScreenError(f"rung_screen keep must be in 1..pop_size - 1 = {pop_size - 1}, got {keep}")
    return RungScreen(steps, keep)


def screen_line(screen: Mapping[str, Any], rung_values: int, evaluations: int) -> str:
    """``show``'s line about a screened run: R, k and how many of its fitness values are rung values."""
    return (f"rung screen: every body trained to {screen['steps']:,} steps, the best {screen['keep']} of each "
            f"generation to the full budget; {rung_values} of the {evaluations} fitness values are rung values")


__all__ = ["PREFIX_SCHEDULES", "RUNG_PROTOCOL", "SCREENED_PROTOCOLS", "RungScreen", "RungScreenError",
           "check_rung_screen", "parse_rung_flag", "screen_line"]
