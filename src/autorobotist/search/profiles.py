"""Agent profiles: named settings of the agent's switches (fields of :class:`~autorobotist.search.auto.AgentConfig`).

``paper`` is the agent as the paper describes it; ``auto+`` turns on this project's improvements, each of which
is also an option of its own (docs/agent.md, "Profiles"):

============================  ==================  ===================================================
switch                        ``paper``           ``auto+``
============================  ==================  ===================================================
``prompt_set``                ``paper``           ``project``: the project's reworded templates
``contested_rules``           False               True: rules whose evidence runs against their
                                                  polarity are listed apart
``fold_claims``               False               True: a claim one skill holds with both polarities
                                                  is folded into one rule
``fold_duplicates``           False               True: copies of one rule (same claim and polarity)
                                                  in one skill are folded into one rule
``transfer_init_context``     False               True: a transfer run's cold start shows the transfer
                                                  block, the imported rules and the reference elites
``prior_only_counts``         ``propose``         ``generations``: generation 0 counts toward K
``history_limit``             None (all)          12 latest entries
============================  ==================  ===================================================

:func:`apply_profile` resolves a run's options: the profile supplies every switch the options do not set.
A configuration without ``profile`` runs with the dataclass defaults: ``auto+``'s values except
``fold_duplicates`` (off), which such a run is labelled with (:data:`UNNAMED`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

PAPER = "paper"
AUTO_PLUS = "auto+"
PRIOR_ONLY_COUNTS = ("generations", "propose")
"""What K (``prior_only_generations``) counts: every generation from 0 (``generations``) or the generations
with a Propose call, generation 0 (the cold start) not counted (``propose``, the paper's K = 5)."""

PROFILE_SWITCHES: dict[str, dict[str, Any]] = {
    PAPER: {"prompt_set": "paper", "contested_rules": False, "fold_claims": False, "fold_duplicates": False,
            "transfer_init_context": False, "prior_only_counts": "propose", "history_limit": None},
    AUTO_PLUS: {"prompt_set": "project", "contested_rules": True, "fold_claims": True, "fold_duplicates": True,
                "transfer_init_context": True, "prior_only_counts": "generations", "history_limit": 12},
}
"""Profile name -> the value of each switch."""
UNNAMED: dict[str, Any] = {**PROFILE_SWITCHES[AUTO_PLUS], "fold_duplicates": False}
"""The switches of a configuration without ``profile`` (the agent's dataclass defaults)."""
PROFILES: tuple[str, ...] = tuple(PROFILE_SWITCHES)
DEFAULT_PROFILE = PAPER
"""The profile a new run gets when it names none (``autorobotist run --method auto``)."""


def apply_profile(options: Mapping[str, Any]) -> dict[str, Any]:
    """``options`` with the switches of its ``profile`` filled in where the options do not set them.

    No ``profile`` (or None): ``options`` unchanged, so the agent's defaults (``auto+``'s values) apply.
    Raises ValueError for an unknown profile."""
    out = dict(options)
    name = out.get("profile")
    if name is None:
        return out
    if name not in PROFILE_SWITCHES:
        raise ValueError(f"profile must be one of {list(PROFILES)}, got {name!r}")
    for key, value in PROFILE_SWITCHES[name].items():
        out.setdefault(key, value)
    return out


def switches_set(options: Mapping[str, Any]) -> dict[str, Any]:
    """The switches whose value in force differs from the profile's: those ``options`` set otherwise, and
    without a profile those of :data:`UNNAMED` that differ from ``auto+``'s."""
    name = options.get("profile")
    named = PROFILE_SWITCHES.get(str(name or AUTO_PLUS), PROFILE_SWITCHES[AUTO_PLUS])
    in_force = {**(UNNAMED if name is None else named), **{k: options[k] for k in named if k in options}}
    return {k: in_force[k] for k in sorted(named) if in_force[k] != named[k]}


def profile_text(options: Mapping[str, Any]) -> str:
    """The agent profile of a run's ``options`` in words: ``paper`` or ``auto+`` (a configuration without a
    profile: ``auto+`` with the switches it runs otherwise), then the switches set otherwise
    (``; fold_claims=True``)."""
    name = options.get("profile") or AUTO_PLUS
    extra = switches_set(options)
    return str(name) + ("; " + ", ".join(f"{k}={v}" for k, v in extra.items()) if extra else "")
