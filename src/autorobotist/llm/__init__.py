"""LLM backends injected into the agent: OpenAI-compatible, offline heuristic, record / replay.

Build one with :func:`make_backend` (``"openai:gpt-5.5"``, ``"offline"``, ``"replay:runs/NAME"``);
:func:`default_backend_spec` picks ``openai:gpt-5.5`` when OPENAI_API_KEY or OPENAI_BASE_URL is set,
else ``offline``.  Backends return raw text; ``skills/parse.py`` parses it.
"""

from autorobotist.llm.base import (
    BACKENDS,
    DEFAULT_MODEL,
    DEFAULT_TEMPERATURE,
    ERR_BAD_CONTEXT,
    ERR_BUDGET,
    ERR_CONNECTION,
    ERR_EMPTY,
    ERR_HTTP,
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
    default_backend_spec,
    make_backend,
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

__all__ = [
    "BACKENDS",
    "DEFAULT_MODEL",
    "DEFAULT_TEMPERATURE",
    "ERR_BAD_CONTEXT",
    "ERR_BUDGET",
    "ERR_CONNECTION",
    "ERR_EMPTY",
    "ERR_HTTP",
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
