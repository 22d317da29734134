"""LLM backends injected into the agent: OpenAI-compatible, offline heuristic, record / replay.

The backends are listed in :data:`BACKENDS` (this module, above their implementations, which import
only the contract in ``llm/base.py``).  Build one with :func:`make_backend` (``"openai:gpt-5.5"``,
``"offline"``, ``"replay:runs/NAME"``); :func:`default_backend_spec` picks ``openai`` (the model a
local server serves) when OPENAI_BASE_URL is set, ``openai:gpt-5.5`` when only OPENAI_API_KEY is, else
``offline``.  Backends return raw text;
``skills/parse.py`` parses it.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from typing import Any

from autorobotist.llm.base import (
    DEFAULT_MODEL,
    DEFAULT_TEMPERATURE,
    ERR_BACKEND,
    ERR_BAD_CONTEXT,
    ERR_BUDGET,
    ERR_CONNECTION,
    ERR_EMPTY,
    ERR_HTTP,
    ERR_MALFORMED,
    ERR_REPLAY_MISS,
    ERR_TIMEOUT,
    ERR_UNAVAILABLE,
    OPERATIONS,
    LLMBackend,
    LLMBudgetExceeded,
    LLMConfigError,
    LLMError,
    LLMReplayMiss,
    LLMRequest,
    LLMResponse,
    LLMUnavailable,
    LLMUsage,
    sha256_text,
)
from autorobotist.llm.offline import OFFLINE_LABEL, OfflineBackend, body_descriptors
from autorobotist.llm.openai_backend import OpenAIBackend, OpenAIConfig
from autorobotist.llm.recording import (
    RECORDS_FILENAME,
    JsonlSink,
    RecordingBackend,
    ReplayBackend,
    load_records,
)

BackendFactory = Callable[..., LLMBackend]


def _make_openai(arg: str, **kw: Any) -> LLMBackend:
    return OpenAIBackend(model=arg or DEFAULT_MODEL, **kw)


def _make_offline(arg: str, **kw: Any) -> LLMBackend:
    if arg:
        raise LLMConfigError(f"the offline backend takes no argument, got 'offline:{arg}'")
    return OfflineBackend(**kw)


def _make_replay(arg: str, **kw: Any) -> LLMBackend:
    records = kw.pop("records", None)
    if records is None or callable(records):
        if not arg:
            raise LLMConfigError("replay needs a records source: 'replay:runs/NAME' or 'replay:FILE.jsonl'")
        records = records(arg) if callable(records) else arg
        if not isinstance(records, (str, os.PathLike)) and not list(records):
            raise LLMConfigError(f"replay source {arg!r} holds no LLM records: nothing to replay (a GA run, or an "
                                 "agent run stopped before its first LLM call?)")
    return ReplayBackend(records, source=arg or "records", **kw)


#: Registry of backend factories ``factory(arg, **kw)``, keyed by the spec prefix.
BACKENDS: dict[str, BackendFactory] = {
    "openai": _make_openai,
    "offline": _make_offline,
    "replay": _make_replay,
}


def make_backend(spec: str, **kw: Any) -> LLMBackend:
    """Build a backend from a spec string.

    ``openai:MODEL`` (``openai`` alone means ``openai:gpt-5.5``), ``offline``, or
    ``replay:SOURCE`` where SOURCE is a JSONL records file or a run folder holding
    ``llm_records.jsonl``.  For replay, ``records=`` may instead pass the records (a list of dicts, a
    path, or a callable ``loader(SOURCE) -> records``, which is how the run store plugs in).  Other
    keyword arguments go to the backend's constructor.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise LLMConfigError(f"empty LLM backend spec; expected one of {_spec_help()}")
    name, _, arg = spec.strip().partition(":")
    factory = BACKENDS.get(name.strip().lower())
    if factory is None:
        raise LLMConfigError(f"unknown LLM backend {spec!r}; expected one of {_spec_help()}")
    return factory(arg.strip(), **kw)


def _spec_help() -> str:
    return "'openai:MODEL', 'offline', 'replay:runs/NAME' (or 'replay:FILE.jsonl')"


def default_backend_spec(env: Mapping[str, str] | None = None) -> str:
    """The backend a run uses when none is named.

    ``openai`` when OPENAI_BASE_URL is set (no model: the preflight takes the one the server serves, or
    the paper's default where it is one of several), ``openai:gpt-5.5`` when only OPENAI_API_KEY is set,
    else ``offline``.
    """
    env = os.environ if env is None else env
    if env.get("OPENAI_BASE_URL", "").strip():
        return "openai"
    if env.get("OPENAI_API_KEY", "").strip():
        return f"openai:{DEFAULT_MODEL}"
    return "offline"


__all__ = [
    "BACKENDS",
    "DEFAULT_MODEL",
    "DEFAULT_TEMPERATURE",
    "ERR_BACKEND",
    "ERR_BAD_CONTEXT",
    "ERR_BUDGET",
    "ERR_CONNECTION",
    "ERR_EMPTY",
    "ERR_HTTP",
    "ERR_MALFORMED",
    "ERR_REPLAY_MISS",
    "ERR_TIMEOUT",
    "ERR_UNAVAILABLE",
    "OFFLINE_LABEL",
    "OPERATIONS",
    "RECORDS_FILENAME",
    "JsonlSink",
    "LLMBackend",
    "LLMBudgetExceeded",
    "LLMConfigError",
    "LLMError",
    "LLMReplayMiss",
    "LLMRequest",
    "LLMResponse",
    "LLMUnavailable",
    "LLMUsage",
    "OfflineBackend",
    "OpenAIBackend",
    "OpenAIConfig",
    "RecordingBackend",
    "ReplayBackend",
    "body_descriptors",
    "default_backend_spec",
    "load_records",
    "make_backend",
    "sha256_text",
]
