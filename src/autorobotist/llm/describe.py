"""What answered an agent's calls, in words: for the tables, CSV columns and figure legends people copy.

:func:`describe_backend` turns a backend spec (``offline``, ``openai:MODEL``, ``replay:SOURCE``) into
one line: ``offline heuristic — no language model``, ``openai:MODEL via HOST`` (``HOST`` from the run's
``llm_host`` option, else from the label the store recorded; left out when neither has one), ``replay
of …`` (the replayed run's recorded label when the store has it, else the source as given).
:func:`agent_setup` reads a run's options: the backend, and the agent profile (``profile``) and prompt
set (``prompts``) when the run records them.  The text comes from stored configurations, so secrets are
scrubbed, control characters stripped, credentials in a host dropped and every part clipped.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import PurePath
from typing import Any

from autorobotist.llm.offline import OFFLINE_LABEL
from autorobotist.sanitize import clip, scrub, strip_control

NOT_RECORDED = "LLM backend not recorded"
"""Description of an agent run whose configuration names no backend (written by hand or by a tool)."""
MODEL_NOT_RECORDED = "model not recorded"
"""Shown for an ``openai`` spec naming no model whose store noted no label (a run not started yet: the
preflight settles the model when it starts)."""
MAX_PART = 160
"""Longest model name, host, profile or prompt-set name shown (characters, before the clipping note)."""


def _text(value: Any, limit: int = MAX_PART) -> str:
    """``value`` as one clean line: secrets scrubbed, control characters gone, whitespace folded, clipped."""
    if value is None:
        return ""
    return clip(" ".join(strip_control(scrub(str(value))).split()), limit)


def public_host(host: Any) -> str:
    """``host:port`` of an ``llm_host`` option or a URL: a scheme, user info (``user:key@``), any path,
    query or fragment are dropped."""
    text = _text(host)
    if "://" in text:
        text = text.split("://", 1)[1]
    text = text.split("/", 1)[0].rpartition("@")[2]
    return text.split("?", 1)[0].split("#", 1)[0]


def _label_parts(label: Any) -> tuple[str, str]:
    """(model, host) of an openai backend's label ``MODEL via URL`` ("" where the label has none)."""
    text = _text(label, 4 * MAX_PART)
    model, sep, where = text.partition(" via ")
    if not sep:
        return "", ""
    host = public_host(where) if "://" in where else _text(where)
    return model.strip(), host


def describe_backend(spec: Any, host: Any = None, recorded_label: Any = None) -> str:
    """One line saying what answers the calls of backend ``spec``.

    ``host``: the run's ``llm_host`` (``host:port``) for an ``openai`` spec; ``recorded_label``: the
    label the run store noted for its backend (meta ``llm_label``): for ``openai`` it supplies the model
    (a spec naming none) and the host (a run without ``llm_host``), for a replay the backend that was
    recorded.  An unknown spec is shown as it is.
    """
    text = _text(spec)
    if not text:
        return NOT_RECORDED
    name, _, arg = text.partition(":")
    name, arg = name.strip().lower(), arg.strip()
    if name == "offline":
        return OFFLINE_LABEL
    if name == "openai":
        label_model, label_host = _label_parts(recorded_label) if recorded_label else ("", "")
        where = public_host(host) or label_host
        model = arg or label_model
        return (f"openai:{model}" if model else f"openai ({MODEL_NOT_RECORDED})") + (f" via {where}" if where else "")
    if name == "replay":
        label = _text(recorded_label, 4 * MAX_PART) if recorded_label is not None else ""
        return label if label.startswith("replay of ") else f"replay of {arg or 'records'}"
    return text


def prompt_set_name(prompts: Any) -> str:
    """The name of a ``prompts`` option (a folder or file of templates): its last path part."""
    text = _text(prompts, 4 * MAX_PART)
    return (PurePath(text.rstrip("/\\")).name or text) if text else ""


@dataclass(frozen=True)
class AgentSetup:
    """What produced an agent run's decisions, in words."""

    llm: str
    """The backend (:func:`describe_backend`)."""
    profile: str = ""
    """The agent profile of the run's ``profile`` option ("" when the run records none)."""
    prompts: str = ""
    """The prompt set of the run's ``prompts`` option (its folder name; "" for the package templates)."""

    def text(self) -> str:
        """``llm``, then ``profile P`` and ``prompts S`` when recorded, separated by ``; ``."""
        parts = [self.llm]
        if self.profile:
            parts.append(f"profile {self.profile}")
        if self.prompts:
            parts.append(f"prompts {self.prompts}")
        return "; ".join(parts)


def agent_setup(options: Mapping[str, Any], recorded_label: Any = None) -> AgentSetup:
    """The :class:`AgentSetup` of a run's ``options`` (``llm``, ``llm_host``, ``profile``, ``prompts``);
    ``recorded_label``: the store's meta ``llm_label`` (None when it has none)."""
    return AgentSetup(describe_backend(options.get("llm"), options.get("llm_host"), recorded_label),
                      _text(options.get("profile")) if options.get("profile") else "",
                      prompt_set_name(options.get("prompts")) if options.get("prompts") else "")


__all__ = ["MODEL_NOT_RECORDED", "NOT_RECORDED", "AgentSetup", "agent_setup", "describe_backend", "prompt_set_name",
           "public_host"]
