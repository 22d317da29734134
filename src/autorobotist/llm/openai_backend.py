"""``openai:MODEL`` — chat completions through the official ``openai`` client.

Works with api.openai.com and with OpenAI-compatible servers (vLLM, Ollama, llama.cpp) through
OPENAI_BASE_URL; a base URL without OPENAI_API_KEY uses a dummy key.  The backend owns retries
(exponential backoff with jitter, honouring Retry-After), a per-run token / cost budget and a
consecutive-failure circuit that half-opens after a cool-down of refused calls; it never raises for
service failures and never lets the API key into a response, an error text, a log line or its repr.
"""

from __future__ import annotations

import email.utils
import logging
import math
import os
import random
import re
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields, replace
from typing import Any
from urllib.parse import urlsplit, urlunsplit

from autorobotist.llm.base import (
    DEFAULT_MODEL,
    DEFAULT_TEMPERATURE,
    ERR_BUDGET,
    ERR_CONNECTION,
    ERR_EMPTY,
    ERR_HTTP,
    ERR_MALFORMED,
    ERR_TIMEOUT,
    ERR_TOO_LONG,
    ERR_UNAVAILABLE,
    LLMBackend,
    LLMConfigError,
    LLMRequest,
    LLMResponse,
    LLMUsage,
    estimate_tokens,
)
from autorobotist.llm.openai_watch import Watch, http_client_module, stream_socket
from autorobotist.llm.openai_wire import Answer, MalformedAnswer, StreamReader, length_error, parse_completion
from autorobotist.llm.sanitize import clip, register_secret, safe_server_text, strip_control
from autorobotist.llm.sanitize import scrub as scrub_known

log = logging.getLogger(__name__)

#: Key used when a base URL is given without OPENAI_API_KEY (local servers ignore it).
DUMMY_API_KEY = "sk-no-key-required"
#: The endpoint used when OPENAI_BASE_URL is not set.
OPENAI_API_URL = "https://api.openai.com/v1"
_REDACTED = "[REDACTED]"
_KEYLIKE = re.compile(r"\b(sk-[A-Za-z0-9_\-*]{6,}|Bearer\s+[A-Za-z0-9_\-.=*]{6,})")
_RETRYABLE_STATUS = {408, 409, 429}
_FATAL_STATUS = {401, 403, 404}
_MAX_ADAPTATIONS = 3
#: Default per-call completion-token cap (bounds what one answer can cost or weigh).
DEFAULT_MAX_TOKENS = 16384
#: A streamed answer may be this many times ``max_response_bytes`` on the wire (each token is an event of
#: ~100–200 bytes); its text is bounded by ``max_text_chars``.
STREAM_OVERHEAD = 16
#: Fewest completion tokens worth asking for: a prompt leaving less room in the context is refused as too long.
MIN_ANSWER_TOKENS = 128


@dataclass(frozen=True)
class OpenAIConfig:
    """Settings of :class:`OpenAIBackend` (all optional; request ``params`` override the sampling ones)."""

    temperature: float | None = DEFAULT_TEMPERATURE
    """Sampling temperature (paper: 1.0); None leaves it to the server."""
    max_tokens: int | None = DEFAULT_MAX_TOKENS
    """Per-call completion-token cap (a bound on what one answer may cost); None leaves it to the server."""
    context_tokens: int | None = None
    """The server's context length in tokens (the preflight's finding, or ``--llm-context``): each request's
    ``max_tokens`` is fitted to what the prompt leaves of it.  None: learnt from the first length error."""
    stream: bool = True
    """Stream answers (server-sent events, with ``stream_options.include_usage``), so ``timeout_s`` bounds
    the silence between chunks rather than the whole answer; a server that answers with a whole JSON
    body instead is read as one, and one that refuses the parameter gets plain requests."""
    timeout_s: float = 60.0
    """Per-attempt timeout in seconds: connecting, and each silence of a streamed answer once it has begun."""
    first_token_timeout_s: float = 300.0
    """Longest wait for an answer's first chunk (the server's queue and its reading of the prompt)."""
    answer_timeout_s: float = 900.0
    """Longest a streamed answer may keep arriving after its first chunk."""
    max_retries: int = 4
    """Retries after the first attempt for 408/409/429/5xx, connection errors and timeouts."""
    call_deadline_s: float = 600.0
    """Wall-clock limit for the waits of one call (first chunks, whole JSON bodies, retries and their delays);
    no attempt starts after it.  A streamed answer that is arriving is bounded by ``timeout_s`` and
    ``answer_timeout_s`` instead."""
    backoff_base_s: float = 1.0
    """First retry delay; doubles per retry."""
    backoff_max_s: float = 60.0
    """Cap of the exponential delay."""
    jitter: float = 0.25
    """Random extra delay, as a fraction of the exponential delay (0 disables)."""
    retry_after_max_s: float = 60.0
    """Cap on a server's Retry-After."""
    max_response_bytes: int = 4 * 1024 * 1024
    """Largest answer body read; a longer one is a failed call (read stops there: memory stays bounded).  A
    streamed answer may take ``STREAM_OVERHEAD`` (16) times this on the wire (its events' framing)."""
    max_text_chars: int = 200_000
    """Longest answer text accepted; a longer one is a failed call (only its start is kept in the record)."""
    slow_call_s: float = 30.0
    """A call slower than this prints a warning line."""
    json_mode: bool = True
    """Ask for ``response_format={"type": "json_object"}``; dropped for good if the server rejects it."""
    max_tokens_total: int | None = None
    """Hard per-run budget of tokens (prompt + completion); once reached, calls are refused."""
    max_cost_usd: float | None = None
    """Hard per-run cost budget in USD (needs the per-1k prices below)."""
    price_in_per_1k: float = 0.0
    """USD per 1,000 prompt tokens."""
    price_out_per_1k: float = 0.0
    """USD per 1,000 completion tokens."""
    failure_threshold: int = 5
    """Consecutive failed calls after which the backend marks itself unavailable (the circuit opens)."""
    cooldown_calls: int = 5
    """Half-open circuit: calls refused while it is open before the next call is sent as a trial (a working
    trial closes the circuit, a failed one re-opens it for another cool-down).  Counted in calls, not
    seconds, so a run and its replay take the same path.  A non-retryable error (a rejected key) keeps
    the circuit open for good (``reset_circuit`` or a resumed run retries)."""
    system_prompt: str | None = None
    """Optional system message; in JSON mode a short one is added when the prompt never says 'JSON'."""


_CONFIG_FIELDS = {f.name for f in fields(OpenAIConfig)}


def _check_config(c: OpenAIConfig) -> None:
    """One-line :class:`LLMConfigError` for a setting that cannot work (NaN, negative, zero timeouts)."""
    def finite(name: str, low: float, strict: bool) -> None:
        v = getattr(c, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < low or (
                strict and v == low):
            op = ">" if strict else ">="
            raise LLMConfigError(f"openai backend option {name} must be a finite number {op} {low:g}, got {v!r}")

    for name in ("timeout_s", "call_deadline_s", "first_token_timeout_s", "answer_timeout_s"):
        finite(name, 0.0, True)
    for name in ("backoff_base_s", "backoff_max_s", "jitter", "retry_after_max_s", "slow_call_s",
                 "price_in_per_1k", "price_out_per_1k"):
        finite(name, 0.0, False)
    for name, low in (("max_retries", 0), ("failure_threshold", 1), ("cooldown_calls", 1), ("max_response_bytes", 1),
                      ("max_text_chars", 1)):
        v = getattr(c, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise LLMConfigError(f"openai backend option {name} must be an integer >= {low}, got {v!r}")
    if c.max_tokens is not None and (isinstance(c.max_tokens, bool) or not isinstance(c.max_tokens, int)
                                     or c.max_tokens < 1):
        raise LLMConfigError(f"openai backend option max_tokens must be an integer >= 1 or None, got {c.max_tokens!r}")
    if c.context_tokens is not None and (isinstance(c.context_tokens, bool) or not isinstance(c.context_tokens, int)
                                         or not 2 * MIN_ANSWER_TOKENS <= c.context_tokens < 10**8):
        raise LLMConfigError(f"openai backend option context_tokens must be an integer >= {2 * MIN_ANSWER_TOKENS} "
                             f"or None, got {c.context_tokens!r}")


def check_options(options: Mapping[str, Any] | None) -> dict[str, Any]:
    """``options`` (OpenAIConfig field → value, e.g. from ``--llm-timeout`` or an experiment's
    ``llm_options``) checked by name, type and range; raises :class:`LLMConfigError` with one line."""
    opts = dict(options or {})
    unknown = sorted(set(opts) - _CONFIG_FIELDS)
    if unknown:
        raise LLMConfigError(f"unknown openai backend option(s) {unknown}; known: {sorted(_CONFIG_FIELDS)}")
    _check_config(replace(OpenAIConfig(), **opts))
    return opts


def parse_retry_after(headers: Mapping[str, str] | None, now: float | None = None) -> float | None:
    """Seconds to wait from ``retry-after-ms`` / ``Retry-After`` (seconds or HTTP date), else None."""
    if not headers:
        return None
    lower = {str(k).lower(): str(v) for k, v in headers.items()}
    ms = lower.get("retry-after-ms")
    if ms is not None:
        try:
            return max(0.0, float(ms) / 1000.0)
        except ValueError:
            pass
    ra = lower.get("retry-after")
    if ra is None:
        return None
    try:
        return max(0.0, float(ra))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(ra)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - (time.time() if now is None else now))


def _public_url(url: str | None) -> str | None:
    """``url`` without user-info (``user:pass@``), query or fragment."""
    if not url:
        return None
    parts = urlsplit(url)
    netloc = parts.hostname or ""
    if parts.port:
        netloc = f"{netloc}:{parts.port}"
    return urlunsplit((parts.scheme, netloc, parts.path, "", ""))


class _EmptyStream(Exception):
    """A 200 stream with no event: how llama-cpp-python's server answers a streamed prompt that does not fit."""


class _Interrupted(Exception):
    """A stream that ended without a finish_reason: the server cut the answer off (llama-cpp-python's
    ``--interrupt_requests``, on by default, ends a stream when another request waits)."""


def check_base_url(url: str) -> None:
    """:class:`LLMConfigError` (one line) unless ``url`` is an http:// or https:// URL with a host (a bad one
    would only show as retries and then a GA run)."""
    try:
        parts = urlsplit(url)
        ok = parts.scheme in ("http", "https") and bool(parts.hostname) and (parts.port or 1) > 0
        shown = repr(_public_url(url))
    except ValueError:  # a port that is not a number, a bad IPv6 literal
        ok, shown = False, "(unparsable)"
    if not ok:
        raise LLMConfigError(f"the LLM base URL {shown} (OPENAI_BASE_URL) is not an http:// or https:// URL "
                             "with a host, e.g. http://127.0.0.1:8000/v1")


def resolve_endpoint(api_key: str | None = None, base_url: str | None = None,
                     env: Mapping[str, str] | None = None) -> tuple[str | None, str]:
    """``(base_url, api_key)`` of an openai backend: the arguments, else OPENAI_API_KEY / OPENAI_BASE_URL
    from ``env`` (the process environment by default).  The base URL is checked (None: the OpenAI API);
    a base URL without a key gets the dummy key; neither is a one-line :class:`LLMConfigError`."""
    env = os.environ if env is None else env
    key = api_key if api_key is not None else env.get("OPENAI_API_KEY", "").strip() or None
    base = base_url if base_url is not None else env.get("OPENAI_BASE_URL", "").strip() or None
    if base is not None:
        check_base_url(base)
    if key is None:
        if base is None:
            raise LLMConfigError("the openai backend needs OPENAI_API_KEY (or OPENAI_BASE_URL for a local "
                                 "OpenAI-compatible server); use --llm offline to run without a language model")
        key = DUMMY_API_KEY
    return base, key


class OpenAIBackend(LLMBackend):
    """Chat-completions backend; see the module docstring.  Thread-safe.

    ``api_key`` / ``base_url`` default to OPENAI_API_KEY / OPENAI_BASE_URL from ``env`` (the process
    environment by default).  ``sleep`` is the delay function (tests inject a fake); ``seed`` seeds
    the jitter.  Extra keyword arguments set :class:`OpenAIConfig` fields.
    """

    name = "openai"
    is_language_model = True
    concurrent_calls = True  # state under self._lock; the openai client is thread-safe

    def __init__(
        self,
        model: str = DEFAULT_MODEL,
        *,
        api_key: str | None = None,
        base_url: str | None = None,
        config: OpenAIConfig | None = None,
        sleep: Callable[[float], None] = time.sleep,
        env: Mapping[str, str] | None = None,
        seed: int | None = None,
        **overrides: Any,
    ) -> None:
        super().__init__()
        unknown = set(overrides) - _CONFIG_FIELDS
        if unknown:
            raise LLMConfigError(f"unknown openai backend option(s) {sorted(unknown)}; known: {sorted(_CONFIG_FIELDS)}")
        self.config = replace(config or OpenAIConfig(), **overrides)
        _check_config(self.config)
        self.model = model or DEFAULT_MODEL
        self.base_url, key = resolve_endpoint(api_key, base_url, env)
        self.__api_key = key
        if key != DUMMY_API_KEY:
            register_secret(key)
        self._sleep = sleep
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._client: Any = None
        self._consecutive_failures = 0
        self._available = True
        self._unavailable_reason = ""
        self._permanent = False
        self._refused = 0
        # Adaptations learnt from 400 answers, kept for the rest of the run.
        self._json_mode = self.config.json_mode
        self._send_temperature = True
        host = urlsplit(self.base_url).hostname if self.base_url else "api.openai.com"
        self._token_param = "max_completion_tokens" if host == "api.openai.com" else "max_tokens"
        self._stream = self.config.stream
        self._stream_usage = True
        # The server's context and how many tokens a prompt character is worth there (learnt from answers).
        self._context = self.config.context_tokens
        self._tokens_per_char = 0.0
        # Calls the server takes at once (None: as many as the run sends), learnt from 429/503 and queueing.
        self._limit: int | None = None
        self._in_flight = 0
        self._sending = 0  # attempts on the wire now (each call's retries included)
        self._slots = threading.Condition()
        self._holding = threading.local()
        self._ok_streak = 0
        self._fastest_first_s: float | None = None

    # ----- identity -----------------------------------------------------------------------------
    @property
    def label(self) -> str:
        where = _public_url(self.base_url) or "the OpenAI API"
        return f"{self.model} via {where}"

    @property
    def available(self) -> bool:
        return self._available

    @property
    def half_open(self) -> bool:
        """The circuit half-opens after ``cooldown_calls`` refused calls, unless a rejected key opened it."""
        return not self._permanent

    @property
    def unavailable_reason(self) -> str:
        """Why the circuit opened ('' while available)."""
        return self._unavailable_reason

    @property
    def json_mode(self) -> bool:
        """Whether ``response_format`` is still being sent (False after a server rejected it)."""
        return self._json_mode

    def __repr__(self) -> str:
        return (
            f"OpenAIBackend(model={self.model!r}, base_url={_public_url(self.base_url)!r}, available={self._available})"
        )

    def scrub(self, text: str) -> str:
        """``text`` with the API key and anything key-like replaced by ``[REDACTED]``."""
        if not text:
            return text
        key = self.__api_key
        if key and key != DUMMY_API_KEY and len(key) >= 4:
            text = text.replace(key, _REDACTED)
        return scrub_known(_KEYLIKE.sub(_REDACTED, text))

    # ----- budget / circuit ---------------------------------------------------------------------
    def budget_exceeded(self) -> str | None:
        """A reason string once the token or cost budget is spent, else None."""
        u, c = self._usage, self.config
        if c.max_tokens_total is not None and u.tokens_total >= c.max_tokens_total:
            return f"budget exceeded: {u.tokens_total} tokens used of max_tokens_total={c.max_tokens_total}"
        if c.max_cost_usd is not None and u.cost_usd >= c.max_cost_usd:
            return f"budget exceeded: ${u.cost_usd:.4f} spent of max_cost_usd=${c.max_cost_usd:.4f}"
        return None

    def reset_circuit(self) -> None:
        """Mark the backend available again (e.g. after the operator fixed the endpoint)."""
        with self._lock:
            self._available = True
            self._consecutive_failures = 0
            self._unavailable_reason = ""
            self._permanent = False
            self._refused = 0

    def _record_outcome(self, ok: bool, error: str = "", fatal: bool = False) -> None:
        with self._lock:
            if ok:
                self._consecutive_failures = 0
                if not self._available:  # a half-open trial worked: close the circuit
                    self._available = True
                    self._unavailable_reason = ""
                    log.warning("LLM backend %s answers again: circuit closed", self.label)
                return
            self._consecutive_failures += 1
            n = self._consecutive_failures
            self._permanent = self._permanent or fatal
            if not self._available:  # a failed half-open trial: another cool-down
                self._refused = 0
                self._unavailable_reason = f"{self._unavailable_reason.split(' (last: ')[0]} (last: {error})"
            elif fatal or n >= self.config.failure_threshold:
                self._available = False
                self._refused = 0
                why = (
                    "a non-retryable error"
                    if fatal and n < self.config.failure_threshold
                    else (f"{n} consecutive failed calls")
                )
                self._unavailable_reason = f"{why} (last: {error})"
                log.warning(
                    "LLM BACKEND UNAVAILABLE: %s marked unavailable after %s; the agent falls back "
                    "to GA mutation %s",
                    self.label,
                    self._unavailable_reason,
                    "for the rest of the run" if self._permanent
                    else f"and tries again after {self.config.cooldown_calls} refused calls",
                )

    # ----- the call -----------------------------------------------------------------------------
    def _get_client(self) -> Any:
        if self._client is None:
            try:
                import openai
            except ImportError as exc:  # pragma: no cover - openai is a declared dependency
                raise LLMConfigError("the openai backend needs the 'openai' package: pip install openai") from exc
            self._client = openai.OpenAI(
                api_key=self.__api_key, base_url=self.base_url, max_retries=0, timeout=self.config.timeout_s
            )
        return self._client

    def _refusal(self, req: LLMRequest, kind: str, message: str) -> LLMResponse:
        return LLMResponse(text="", error=message, error_kind=kind, model=self._model_for(req), attempts=0)

    def _model_for(self, req: LLMRequest) -> str:
        return str(req.params.get("model") or self.model)

    def _messages(self, prompt: str, json_mode: bool) -> list[dict[str, str]]:
        msgs: list[dict[str, str]] = []
        system = self.config.system_prompt
        if system is None and json_mode and "json" not in prompt.lower():
            system = "Answer with a single JSON object."
        if system:
            msgs.append({"role": "system", "content": system})
        msgs.append({"role": "user", "content": prompt})
        return msgs

    def _prompt_tokens(self, messages: list[dict[str, str]]) -> int:
        """The prompt's tokens as this server counts them: the generous estimate, or the ratio the server's
        own counts showed, whichever is larger (a few tokens per message for the chat template)."""
        chars = sum(len(m["content"]) for m in messages)
        est = sum(estimate_tokens(m["content"]) for m in messages) + 8 * len(messages)
        with self._lock:
            ratio = self._tokens_per_char
        return max(est, math.ceil(chars * ratio) + 8 * len(messages))

    def _answer_room(self, messages: list[dict[str, str]], cap: int | None) -> tuple[int | None, str]:
        """``(max_tokens to send, '')``, or ``(None, why)`` when the prompt leaves no room in the context."""
        with self._lock:
            context = self._context
        if not context:
            return cap, ""
        prompt = self._prompt_tokens(messages)
        room = context - prompt - (16 + context // 64)
        if room < MIN_ANSWER_TOKENS:
            return None, (f"prompt too long for the server's context: about {prompt} tokens of {context}, "
                          f"leaving under {MIN_ANSWER_TOKENS} for the answer")
        return (min(cap, room) if cap else room), ""

    def _learn_length(self, msg: str, messages: list[dict[str, str]]) -> bool:
        """Take the context (and the prompt's exact tokens) from a length error; False when it is none."""
        found = length_error(msg)
        if found is None:
            return False
        with self._lock:
            if found.context_tokens:
                self._context = found.context_tokens
            if found.prompt_tokens:
                chars = max(1, sum(len(m["content"]) for m in messages))
                self._tokens_per_char = max(self._tokens_per_char, (found.prompt_tokens - 8 * len(messages)) / chars)
            elif self._context:  # no count given: assume the prompt is worth more than we thought
                self._tokens_per_char = max(self._tokens_per_char * 1.25, 1.0 / 2.0)
        return True

    def concurrency_limit(self) -> int | None:
        with self._lock:
            return self._limit

    def _take_slot(self, deadline: float) -> None:
        """Wait (until ``deadline`` at most) for fewer attempts in flight than :meth:`concurrency_limit`, so a
        retry after a 429 or an interrupted stream waits its turn as a new call does."""
        with self._slots:
            while self._limit is not None and self._sending >= self._limit and time.perf_counter() < deadline:
                self._slots.wait(min(0.5, max(0.01, deadline - time.perf_counter())))
            self._sending += 1
            self._holding.held = True

    def _holds_slot(self) -> bool:
        return bool(getattr(self._holding, "held", False))

    def _give_slot(self) -> None:
        with self._slots:
            self._sending -= 1
            self._holding.held = False
            self._slots.notify_all()

    def _fewer_at_once(self, why: str) -> None:
        with self._lock:
            now = max(1, self._in_flight)
            new = max(1, (min(now, self._limit or now) + 1) // 2)
            if self._limit is None or new < self._limit:
                self._limit = new
                log.warning("%s: %s; sending at most %d call%s at once", self.label, why, new, "" if new == 1 else "s")
            self._ok_streak = 0

    def _went_through(self, first_s: float | None) -> None:
        """A call succeeded: its wait for the first chunk tells whether it queued behind others."""
        with self._lock:
            queued = False
            if first_s is not None:
                fastest = self._fastest_first_s
                queued = fastest is not None and first_s > max(5.0, 4.0 * fastest) and self._in_flight > 0
                self._fastest_first_s = first_s if fastest is None else min(fastest, first_s)
            if not queued and self._limit is not None:
                self._ok_streak += 1
                if self._ok_streak >= 4 * self._limit:
                    self._limit += 1
                    self._ok_streak = 0
        if queued:
            self._fewer_at_once(f"a call waited {first_s:.0f}s for its first token (the server queues calls)")

    def _complete(self, req: LLMRequest) -> LLMResponse:
        with self._lock:
            if not self._available:
                if self._permanent or self._refused < self.config.cooldown_calls:
                    self._refused += 1
                    return self._refusal(req, ERR_UNAVAILABLE, f"LLM backend unavailable: {self._unavailable_reason}")
                self._refused = 0  # half-open: this call is the trial
            over = self.budget_exceeded()
        if over:
            return self._refusal(req, ERR_BUDGET, over)
        self._get_client()  # raises LLMConfigError when the package is missing
        with self._lock:
            self._in_flight += 1
        try:
            return self._call(req)
        finally:
            with self._lock:
                self._in_flight -= 1

    def _call(self, req: LLMRequest) -> LLMResponse:
        import openai

        client = self._client
        c = self.config
        model = self._model_for(req)
        temperature = req.params.get("temperature", c.temperature)
        cap = req.params.get("max_tokens", c.max_tokens)
        opts: dict[str, Any] = {
            "json": self._json_mode,
            "temperature": self._send_temperature,
            "token_param": self._token_param,
            "stream": self._stream,
            "stream_usage": self._stream_usage,
        }
        t0 = time.perf_counter()
        deadline = t0 + c.call_deadline_s
        sent = retries = adaptations = lengths = 0
        error = kind = ""
        fatal = False
        plain_once = False  # this call goes on without streaming (an empty stream hid the server's error)
        broke_empty = stale = False
        while True:
            messages = self._messages(req.prompt, opts["json"])
            max_tokens, too_long = self._answer_room(messages, int(cap) if cap else None)
            if too_long:  # the agent shortens its prompt or falls back; the server is not at fault
                return LLMResponse(text="", error=too_long, error_kind=ERR_TOO_LONG, model=model, attempts=sent,
                                   latency_s=time.perf_counter() - t0)
            left = deadline - time.perf_counter()
            attempt_timeout = max(0.1, min(c.timeout_s, left))
            first_s = max(0.1, min(c.first_token_timeout_s, left))
            kwargs: dict[str, Any] = {"model": model, "messages": messages,
                                      "timeout": self._timeout(attempt_timeout, first_s)}
            if temperature is not None and opts["temperature"]:
                kwargs["temperature"] = float(temperature)
            if max_tokens:
                kwargs[str(opts["token_param"])] = int(max_tokens)
            if opts["json"]:
                kwargs["response_format"] = {"type": "json_object"}
            if opts["stream"] and not plain_once:
                kwargs["stream"] = True
                if opts["stream_usage"]:
                    kwargs["stream_options"] = {"include_usage": True}
            retry_after: float | None = None
            sent += 1
            started = time.monotonic()
            watch: Watch | None = None
            broke_empty = False
            self._take_slot(deadline)
            try:
                with client.chat.completions.with_streaming_response.create(**kwargs) as raw:
                    broke_empty = bool(kwargs.get("stream")) and not plain_once  # a 200 stream: no event yet
                    watch = Watch(stream_socket(raw), first_s=first_s, silence_s=attempt_timeout,
                                  answer_s=c.answer_timeout_s, start=started)
                    with watch:
                        answer = self._read_answer(raw, deadline, watch)
            except openai.APIStatusError as exc:
                status = int(exc.status_code)
                msg = safe_server_text(self.scrub(str(getattr(exc, "message", "") or exc)))
                if status == 400 and lengths < 2 and self._learn_length(msg, messages):
                    lengths += 1
                    log.info("%s: the prompt and max_tokens exceed the context (%s); fitting max_tokens",
                             self.label, msg[:200])
                    continue
                if status == 400 and adaptations < _MAX_ADAPTATIONS and self._adapt(opts, msg, kwargs):
                    adaptations += 1
                    log.info("%s: server rejected a parameter (%s); retrying without it", self.label, msg[:200])
                    continue
                error, kind = f"HTTP {status} from the server: {msg}", ERR_HTTP
                retryable = status in _RETRYABLE_STATUS or status >= 500
                fatal = status in _FATAL_STATUS
                retry_after = parse_retry_after(getattr(exc.response, "headers", None))
                if status in (429, 503):
                    self._fewer_at_once(f"the server answered HTTP {status}")
            except _EmptyStream as exc:
                if not plain_once:  # ask once more without streaming: the server then says what is wrong
                    plain_once = stale = True  # the server may have closed the connection the pool keeps
                    log.info("%s: %s; asking again without streaming", self.label, exc)
                    continue
                error, kind, retryable = str(exc), ERR_MALFORMED, False
            except _Interrupted as exc:
                error, kind, retryable = str(exc), ERR_CONNECTION, True
                self._fewer_at_once("the server cut a streamed answer off")
            except openai.APITimeoutError:
                waited = min(time.monotonic() - started, max(attempt_timeout, first_s))
                error, kind, retryable = f"timed out after {waited:.3g}s", ERR_TIMEOUT, True
            except openai.APIConnectionError as exc:
                if stale:  # the pooled connection the server had closed: once more on a new one
                    stale = False
                    continue
                if broke_empty and watch is not None and watch.first_chunk_s is None and not watch.reason:
                    plain_once = stale = True  # a 200 stream that broke before its first event (llama-cpp-python
                    log.info("%s: the stream broke before its first event; asking again without streaming",
                             self.label)  # refusing a prompt that does not fit): ask plainly, once
                    continue
                cause = exc.__cause__ or exc
                error = safe_server_text(self.scrub(f"connection error: {type(cause).__name__}: {cause}"))
                kind, retryable = ERR_CONNECTION, True
            except MalformedAnswer as exc:
                error, kind, retryable = safe_server_text(self.scrub(str(exc))), ERR_MALFORMED, False
            except openai.OpenAIError as exc:
                error, kind, retryable = safe_server_text(self.scrub(f"{type(exc).__name__}: {exc}")), ERR_HTTP, False
            except Exception as exc:  # the answer broke off mid-body, or the client choked on it
                if broke_empty and watch is not None and watch.first_chunk_s is None and not watch.reason:
                    plain_once = stale = True  # as above: a 200 stream that broke before its first event
                    continue
                error = safe_server_text(self.scrub(f"answer unreadable: {type(exc).__name__}: {exc}"))
                kind, retryable = ERR_CONNECTION, True
            else:
                self._give_slot()
                self._learn_ratio(answer, messages)
                self._went_through(watch.first_chunk_s if watch is not None else None)
                return self._success(req, answer, model, opts, sent, time.perf_counter() - t0)
            finally:
                if self._holds_slot():
                    self._give_slot()
            if watch is not None and watch.reason and kind != ERR_MALFORMED:
                error, kind, retryable = watch.reason, ERR_TIMEOUT, True
            if not retryable or retries >= c.max_retries:
                break
            delay = self._delay(retries + 1, retry_after)
            left = deadline - time.perf_counter()
            if delay + 0.1 >= left:
                error = f"{error}; call deadline of {c.call_deadline_s:g}s reached"
                break
            retries += 1
            log.warning("%s: %s; retry %d/%d in %.1fs", self.label, error, retries, c.max_retries, delay)
            self._sleep(delay)
        if retries:
            error = f"{error} (after {retries} retries)"
        latency = time.perf_counter() - t0
        self._warn_if_slow(latency, error)
        self._record_outcome(False, error, fatal)
        return LLMResponse(
            text="",
            error=error,
            error_kind=kind,
            model=model,
            attempts=sent,
            latency_s=latency,
            tokens_in=0,
        )

    def _timeout(self, attempt_s: float, first_s: float) -> Any:
        """The client's timeouts: connecting and sending take ``attempt_s``; a read may wait ``first_s`` (the
        watchdog bounds the silences of an answer that has begun)."""
        return http_client_module().Timeout(attempt_s, read=max(attempt_s, first_s))

    def _learn_ratio(self, answer: Answer, messages: list[dict[str, str]]) -> None:
        """Remember how many tokens a character of prompt is on this server (from its reported count)."""
        if not answer.tokens_in:
            return
        chars = sum(len(m["content"]) for m in messages)
        if chars >= 200:
            with self._lock:
                self._tokens_per_char = max(self._tokens_per_char, (answer.tokens_in - 8 * len(messages)) / chars)

    def _read_answer(self, raw: Any, deadline: float, watch: Watch) -> Answer:
        """The answer of one attempt: a server-sent-events stream, or a whole JSON body."""
        ctype = str(raw.headers.get("content-type", "")).lower()
        if "text/event-stream" not in ctype:
            return parse_completion(self._read_body(raw, deadline, watch))
        reader = StreamReader(self.config.max_text_chars)  # keeps the text only: memory stays bounded by it
        limit, size = STREAM_OVERHEAD * self.config.max_response_bytes, 0
        for line in raw.iter_lines():
            watch.chunk()
            size += len(line) + 1
            if size > limit:
                raise MalformedAnswer(f"answer too large: over {limit} bytes (max_response_bytes)")
            reader.feed(line.encode("utf-8", errors="replace") if isinstance(line, str) else line)
            if reader.done:
                break
        if watch.reason:  # the watchdog ended the stream: a timeout, whatever arrived before it
            raise TimeoutError(watch.reason)
        if reader.events == 0:
            raise _EmptyStream("the stream ended without a single event")
        if reader.finish is None:
            raise _Interrupted("the streamed answer ended without a finish_reason (the server interrupted it, "
                               "e.g. for another request)")
        return reader.answer()

    def _read_body(self, raw: Any, deadline: float, watch: Watch | None = None) -> bytes:
        """The answer body, refusing more than ``max_response_bytes`` or reading past ``deadline``."""
        limit = self.config.max_response_bytes
        declared = raw.headers.get("content-length")
        if declared and declared.isdigit() and int(declared) > limit:
            raise MalformedAnswer(f"answer too large: {int(declared)} bytes declared, limit {limit}")
        chunks: list[bytes] = []
        size = 0
        for chunk in raw.iter_bytes():
            if watch is not None:
                watch.chunk()
            size += len(chunk)
            if size > limit:
                raise MalformedAnswer(f"answer too large: over {limit} bytes (max_response_bytes)")
            if time.perf_counter() > deadline:
                raise MalformedAnswer(f"answer still arriving at the call deadline ({self.config.call_deadline_s:g}s)")
            chunks.append(chunk)
        if watch is not None and watch.reason:
            raise TimeoutError(watch.reason)
        return b"".join(chunks)

    def _warn_if_slow(self, latency: float, error: str = "") -> None:
        if latency >= self.config.slow_call_s:
            tail = f" and failed: {error}" if error else ""
            log.warning("%s: slow LLM call: %.0fs%s", self.label, latency, tail)

    @staticmethod
    def _adapt(opts: dict[str, Any], msg: str, sent: Mapping[str, Any]) -> bool:
        """Change the one request option a 400 names; False when it names none we can drop (a length error
        is handled before this and never drops JSON mode)."""
        low = msg.lower()
        param = str(opts["token_param"])
        if "stream_options" in sent and "stream_options" in low:
            opts["stream_usage"] = False
            return True
        if "stream" in sent and re.search(r"\bstream(ing)?\b", low):
            opts["stream"] = False
            return True
        if param in sent and param in low:
            opts["token_param"] = "max_tokens" if param == "max_completion_tokens" else "max_completion_tokens"
            return True
        if "temperature" in sent and "temperature" in low:
            opts["temperature"] = False
            return True
        if opts["json"] and re.search(r"response_format|json|grammar", low):
            opts["json"] = False
            return True
        return False

    def _delay(self, retry: int, retry_after: float | None) -> float:
        c = self.config
        if retry_after is not None:
            return min(retry_after, c.retry_after_max_s)
        base = min(c.backoff_max_s, c.backoff_base_s * 2 ** (retry - 1))
        with self._lock:
            return base * (1.0 + c.jitter * self._rng.random())

    def _success(
        self, req: LLMRequest, answer: Answer, model: str, opts: dict[str, Any], sent: int, latency: float
    ) -> LLMResponse:
        text = answer.text
        tokens_in = answer.tokens_in or len(req.prompt) // 4
        tokens_out = answer.tokens_out or len(text) // 4
        cost = tokens_in / 1000.0 * self.config.price_in_per_1k + tokens_out / 1000.0 * self.config.price_out_per_1k
        served_model = clip(strip_control(self.scrub(answer.model)), 200) or model
        with self._lock:  # remember what the server accepted
            if opts["json"] != self._json_mode:
                log.warning("%s rejects response_format=json_object; sending plain requests from now on", self.label)
            self._json_mode = bool(opts["json"])
            self._send_temperature = bool(opts["temperature"])
            self._token_param = str(opts["token_param"])
            self._stream = bool(opts["stream"])
            self._stream_usage = bool(opts["stream_usage"])
        self._warn_if_slow(latency)
        error = kind = None
        if not text.strip():
            error = "empty response content" + (f" (finish_reason={answer.finish})" if answer.finish else "")
            kind = ERR_EMPTY
        elif len(text) > self.config.max_text_chars:
            error = f"answer text too long: {len(text)} characters, limit {self.config.max_text_chars} (max_text_chars)"
            kind = ERR_MALFORMED
        if error is not None:
            self._record_outcome(False, error)
            return LLMResponse(
                text="",
                tokens_in=tokens_in,
                tokens_out=tokens_out,
                latency_s=latency,
                error=error,
                error_kind=kind,
                model=served_model,
                attempts=sent,
                cost_usd=cost,
            )
        self._record_outcome(True)
        return LLMResponse(
            text=self.scrub(text),
            tokens_in=tokens_in,
            tokens_out=tokens_out,
            latency_s=latency,
            model=served_model,
            attempts=sent,
            cost_usd=cost,
        )

    # ----- state --------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """JSON-able usage / circuit / adaptation state (so a resumed run keeps its budget)."""
        with self._lock:
            return {
                "usage": self.usage().to_dict(),
                "consecutive_failures": self._consecutive_failures,
                "available": self._available,
                "unavailable_reason": self._unavailable_reason,
                "permanent": self._permanent,
                "refused_since_open": self._refused,
                "json_mode": self._json_mode,
                "send_temperature": self._send_temperature,
                "token_param": self._token_param,
                "stream": self._stream,
                "stream_usage": self._stream_usage,
                "context_tokens": self._context,
                "tokens_per_char": self._tokens_per_char,
            }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        with self._lock:
            u = dict(state.get("usage", {}))
            u.pop("tokens_total", None)
            with self._usage_lock:
                self._usage = LLMUsage(**u)
            self._consecutive_failures = int(state.get("consecutive_failures", 0))
            self._available = bool(state.get("available", True))
            self._unavailable_reason = str(state.get("unavailable_reason", ""))
            self._permanent = bool(state.get("permanent", False))
            self._refused = int(state.get("refused_since_open", 0))
            self._json_mode = bool(state.get("json_mode", self.config.json_mode))
            self._send_temperature = bool(state.get("send_temperature", True))
            self._token_param = str(state.get("token_param", self._token_param))
            self._stream = bool(state.get("stream", self._stream))
            self._stream_usage = bool(state.get("stream_usage", self._stream_usage))
            context = state.get("context_tokens")
            self._context = self.config.context_tokens or (int(context) if isinstance(context, int) else None)
            ratio = state.get("tokens_per_char")
            self._tokens_per_char = float(ratio) if isinstance(ratio, (int, float)) and 0 <= ratio < 10 else 0.0
