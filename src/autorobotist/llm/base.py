"""Backend contract: requests, responses, usage totals, errors and the backend registry.

A backend turns one :class:`LLMRequest` (an operation of ``docs/llm-operations.md`` with its rendered
prompt and structured context) into one :class:`LLMResponse` holding raw text.  Backends never parse
the answer (that is ``skills/parse.py``'s job) and never raise for service failures: a failed call
returns a response whose ``error`` is set.  The agent receives a backend by injection; it never
builds a client itself.
"""

from __future__ import annotations

import hashlib
import threading
import uuid
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass, field
from typing import Any

#: The operations of the agent ↔ backend contract (docs/llm-operations.md).
OPERATIONS: tuple[str, ...] = ("propose_init", "propose", "attribute", "add", "diagnose", "merge")

#: Requests of one batch in flight at once when a run's ``llm_concurrency`` is not set and its backend is a
#: language model (:func:`default_concurrency`): the paper's ``elite_k`` = 5, so a generation's Propose calls
#: all go at once; the most a run may ask for is :data:`MAX_CONCURRENCY`.
DEFAULT_CONCURRENCY = 5
MAX_CONCURRENCY = 64

#: Default model of the paper (Appendix B, "LLM backbone") and its sampling temperature.
DEFAULT_MODEL = "gpt-5.5"
DEFAULT_TEMPERATURE = 1.0

# Stable ``LLMResponse.error_kind`` values (stored in run records).
ERR_BUDGET = "budget_exceeded"
ERR_UNAVAILABLE = "unavailable"
ERR_TIMEOUT = "timeout"
ERR_CONNECTION = "connection"
ERR_HTTP = "http_error"
ERR_EMPTY = "empty_response"
ERR_MALFORMED = "malformed_response"
ERR_BACKEND = "backend_error"
ERR_REPLAY_MISS = "replay_miss"
ERR_BAD_CONTEXT = "bad_context"
ERR_TOO_LONG = "prompt_too_long"
"""The prompt leaves no room for an answer in the server's context (the agent shortens it or falls back;
not a sign that the server is down, so it never counts towards the circuit)."""

#: Characters per token assumed by :func:`estimate_tokens`: lower than English prose (about 4) because the
#: prompts hold grids and JSON, whose digits and punctuation are short tokens.
CHARS_PER_TOKEN = 3.0


def estimate_tokens(text: str) -> int:
    """A deliberately generous estimate of ``text``'s tokens (``len / CHARS_PER_TOKEN``, rounded up), used
    to fit prompts and answers into a server's context before any server has counted them."""
    return -(-len(text) // int(CHARS_PER_TOKEN)) if text else 0


class LLMError(RuntimeError):
    """Base class of LLM-service conditions (raised only on request, see ``LLMResponse.raise_for_error``)."""


class LLMBudgetExceeded(LLMError):
    """The per-run token or cost budget is spent; no further calls are sent."""


class LLMUnavailable(LLMError):
    """The backend's circuit is open after too many consecutive failures."""


class LLMReplayMiss(LLMError):
    """A replayed run asked for a response that was never recorded (strict replay mode)."""


class LLMConfigError(ValueError):
    """A backend cannot be configured as asked (unknown spec, missing key, unreadable records)."""


def check_concurrency(value: object, what: str = "llm_concurrency") -> int:
    """``value`` as a concurrency (an integer 1..:data:`MAX_CONCURRENCY`); :class:`LLMConfigError` naming
    ``what`` otherwise (booleans and floats such as 2.5 are refused, 4.0 is 4)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value):
        raise LLMConfigError(f"{what} must be an integer 1..{MAX_CONCURRENCY}, got {value!r}")
    n = int(value)
    if not 1 <= n <= MAX_CONCURRENCY:
        raise LLMConfigError(f"{what} must be an integer 1..{MAX_CONCURRENCY}, got {n}")
    return n


def default_concurrency(is_language_model: bool) -> int:
    """A run's concurrency when it sets none: :data:`DEFAULT_CONCURRENCY` for a language model, 1 for a
    heuristic backend (it answers in microseconds, and 1 keeps its runs identical to earlier versions)."""
    return DEFAULT_CONCURRENCY if is_language_model else 1


def sha256_text(text: str) -> str:
    """Hex sha256 of ``text`` encoded as UTF-8."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass
class LLMRequest:
    """One operation sent to a backend.

    ``params`` may hold ``model``, ``temperature`` and ``max_tokens``; a backend uses its own
    defaults for the ones that are missing.
    """

    operation: str
    """One of :data:`OPERATIONS`."""
    prompt: str
    """The rendered prompt text (what a language model reads)."""
    context: dict[str, Any] = field(default_factory=dict)
    """The JSON-able structured data the prompt was rendered from (what the offline backend reads)."""
    params: dict[str, Any] = field(default_factory=dict)
    """Sampling parameters: ``model``, ``temperature``, ``max_tokens`` (all optional)."""
    request_id: str = field(default_factory=lambda: uuid.uuid4().hex[:16])
    """Caller-chosen identifier, copied into records."""

    @property
    def prompt_sha256(self) -> str:
        return sha256_text(self.prompt)


@dataclass
class LLMResponse:
    """The raw answer of one request (text only; parsing happens elsewhere).

    ``error`` is None on success; otherwise a human-readable reason (never containing secrets)
    and ``error_kind`` one of the ``ERR_*`` constants of this module.
    """

    text: str
    tokens_in: int = 0
    tokens_out: int = 0
    latency_s: float = 0.0
    error: str | None = None
    error_kind: str | None = None
    backend: str = ""
    """Human-readable label of the backend that answered."""
    model: str = ""
    attempts: int = 0
    """Server attempts made (retries included); 0 when no server was contacted."""
    cost_usd: float = 0.0
    """Estimated price of this call (0 unless per-1k prices are configured)."""
    request_id: str = ""

    @property
    def ok(self) -> bool:
        return self.error is None

    def raise_for_error(self) -> LLMResponse:
        """Return ``self`` when ok; else raise the matching :class:`LLMError` subclass."""
        if self.error is None:
            return self
        cls: type[LLMError] = {
            ERR_BUDGET: LLMBudgetExceeded,
            ERR_UNAVAILABLE: LLMUnavailable,
            ERR_REPLAY_MISS: LLMReplayMiss,
        }.get(self.error_kind or "", LLMError)
        raise cls(self.error)


@dataclass
class LLMUsage:
    """Running totals of one backend instance."""

    calls: int = 0
    """complete() calls, refused ones included."""
    errors: int = 0
    """Calls whose response carried an error."""
    requests_sent: int = 0
    """HTTP attempts actually sent to a server (retries counted)."""
    tokens_in: int = 0
    tokens_out: int = 0
    cost_usd: float = 0.0
    latency_s: float = 0.0

    @property
    def tokens_total(self) -> int:
        return self.tokens_in + self.tokens_out

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["tokens_total"] = self.tokens_total
        return d


class LLMBackend(ABC):
    """A text-producing backend.  Subclasses implement :meth:`_complete` and set ``name``."""

    name: str = "base"
    """Registry name (the part of the spec before ':')."""
    is_language_model: bool = True
    """False for heuristic backends, so reports never present their output as an LLM's."""
    concurrent_calls: bool = False
    """True when :meth:`complete` may run in several threads at once and gains from it (a network
    backend, thread-safe); heuristic and replay backends answer a batch one request after the other."""

    def __init__(self) -> None:
        self._usage = LLMUsage()
        self._usage_lock = threading.Lock()

    @property
    def label(self) -> str:
        """Human-readable description shown in logs and reports."""
        return self.name

    @property
    def available(self) -> bool:
        """False once the backend has given up (circuit open); the agent then degrades to the GA path."""
        return True

    @property
    def half_open(self) -> bool:
        """True when an unavailable backend will try again by itself (its circuit half-opens after a cool-down
        of refused calls): the agent then keeps calling it, so the cool-down runs and a working trial ends the
        degraded state.  False (the default): an unavailable backend is not called again."""
        return False

    def complete(self, req: LLMRequest) -> LLMResponse:
        """Answer ``req``; service failures come back as ``error`` set, never as exceptions.

        Only :class:`LLMError` / :class:`LLMConfigError` propagate (strict replay, a missing client
        package), and errors of requests for an operation not in :data:`OPERATIONS` (a caller's bug);
        any other exception of the backend becomes a failed call (``error_kind="backend_error"``).
        """
        if not isinstance(req, LLMRequest):
            raise TypeError(f"complete() takes an LLMRequest, got {type(req).__name__}")
        try:
            resp = self._complete(req)
        except (LLMError, LLMConfigError):
            raise
        except Exception as exc:  # a backend bug or an answer it choked on: one failed call, not a dead run
            if req.operation not in OPERATIONS:  # a caller's bug, not the service's
                raise
            from autorobotist.llm.sanitize import safe_server_text

            resp = LLMResponse(text="", error=safe_server_text(f"backend failed: {type(exc).__name__}: {exc}", 300),
                               error_kind=ERR_BACKEND)
        resp.request_id = req.request_id
        if not resp.backend:
            resp.backend = self.label
        self._account(resp)
        return resp

    @property
    def concurrency(self) -> int:
        """How many requests of one :meth:`complete_many` batch may be in flight at once (1 here; the
        recording layer of a run sets the run's ``llm_concurrency``)."""
        return 1

    def concurrency_limit(self) -> int | None:
        """How many calls the service takes at once right now, as the backend has learnt it (fewer after
        429 / 503 answers or queueing, more again as calls go through); None: no limit of its own."""
        return None

    def complete_many(self, reqs: list[LLMRequest]) -> list[LLMResponse]:
        """Answer independent requests (none needs another's answer); the responses come in request
        order.  Here one after the other; :class:`~autorobotist.llm.recording.RecordingBackend` may answer
        them concurrently."""
        return [self.complete(r) for r in reqs]

    @abstractmethod
    def _complete(self, req: LLMRequest) -> LLMResponse:
        """Backend-specific work; the base class fills ``request_id``/``backend`` and usage."""

    def _account(self, resp: LLMResponse) -> None:
        with self._usage_lock:
            u = self._usage
            u.calls += 1
            u.errors += 0 if resp.ok else 1
            u.requests_sent += resp.attempts
            u.tokens_in += resp.tokens_in
            u.tokens_out += resp.tokens_out
            u.cost_usd += resp.cost_usd
            u.latency_s += resp.latency_s

    def usage(self) -> LLMUsage:
        """A copy of the running totals."""
        with self._usage_lock:
            return LLMUsage(**asdict(self._usage))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(label={self.label!r})"
