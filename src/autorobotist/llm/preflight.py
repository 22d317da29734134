"""Check an OpenAI-compatible endpoint before a run starts, and learn what the run needs from it.

:func:`probe` is what ``run``, ``resume``, ``experiment`` and ``doctor --llm`` do before anything is
written: it lists the served models (``GET /v1/models``), settles which model the run uses (the named
one, which must be served; or, when none is named, the only one the server serves, or the paper's
default where it is listed), learns the server's context length where the server states it, and
sends one tiny JSON-mode completion to prove the route.  Anything that would make the run fall back
to the GA (a model the server does not serve, a rejected key, nothing listening) raises
:class:`LLMPreflightError` with one line that says what to do.

Where the context length comes from, in order: the caller's value (``--llm-context``); vLLM's
``max_model_len`` in ``/v1/models``; llama.cpp's ``/props`` (``default_generation_settings.n_ctx``);
llama-cpp-python's ``/v1/models`` ``meta``; Ollama's ``/api/show`` (``num_ctx`` of the model's
parameters, else Ollama's own default, which truncates longer prompts silently, so the result carries a
warning).  A server that states none leaves it unknown: the backend then learns it from the first
length error (:mod:`autorobotist.llm.openai_backend`).
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any
from urllib.parse import urlsplit, urlunsplit

from autorobotist.llm.base import DEFAULT_MODEL, LLMConfigError
from autorobotist.sanitize import clip, safe_server_text, scrub, strip_control

#: Ollama's context when a model sets no ``num_ctx`` (its documented default; longer prompts are cut).
OLLAMA_DEFAULT_CONTEXT = 4096
#: The prompt of the proving completion (servers see it; the fake servers of the tests recognise it).
PROBE_PROMPT = 'autorobotist preflight: reply with the JSON object {"ok": true} and nothing else.'
#: Completion tokens the proving call asks for.
PROBE_MAX_TOKENS = 16
_SHOWN_MODELS = 8


class LLMPreflightError(LLMConfigError):
    """The endpoint cannot run the agent as configured (one line saying why and what to do)."""


@dataclass(frozen=True)
class HTTPReply:
    """What one probe request got back: a status (0: no answer) and the body, or the connection error."""

    status: int
    body: bytes = b""
    error: str = ""

    def json(self) -> Any:
        try:
            return json.loads(self.body.decode("utf-8", errors="replace"))
        except ValueError:
            return None


#: ``send(method, url, json_body_or_None, timeout_s) -> HTTPReply``; the default uses httpx.
Transport = Callable[[str, str, "Mapping[str, Any] | None", float], HTTPReply]


@dataclass(frozen=True)
class ProbeResult:
    """What the preflight learnt (JSON-able through :meth:`to_dict`)."""

    base_url: str
    """The endpoint, without credentials or query."""
    model: str
    """The model the run sends."""
    chosen: str
    """How it was settled: ``named``, ``only served model``, ``default`` (the paper's, listed by the server),
    or ``unlisted`` (named; the server does not list its models)."""
    served: tuple[str, ...]
    """The model ids ``/v1/models`` lists (empty when the server does not list them)."""
    context_tokens: int | None
    """The server's context length in tokens, None when it states none."""
    context_source: str
    """Where ``context_tokens`` came from (e.g. ``vLLM max_model_len``)."""
    json_mode: bool | None
    """Whether the proving completion accepted ``response_format=json_object`` (None: not sent)."""
    completion_s: float | None
    """Seconds the proving completion took (None: not sent)."""
    warnings: tuple[str, ...] = field(default_factory=tuple)
    """Things that will work but deserve attention (an Ollama default context, a JSON mode refused)."""

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["served"] = list(self.served)
        d["warnings"] = list(self.warnings)
        return d

    def line(self) -> str:
        """One line for the console: endpoint, model and how it was chosen, context, the proving call."""
        how = {"named": "", "only served model": " (the only model it serves)",
               "default": " (the paper's default, served)", "unlisted": " (the server lists no models)"}[self.chosen]
        ctx = (f"context {self.context_tokens} tokens ({self.context_source})" if self.context_tokens
               else "context length not stated (learnt from the first length error)")
        if self.json_mode is None:
            call = "no test completion sent"
        else:
            call = (f"test completion ok in {self.completion_s:.1f} s"
                    + ("" if self.json_mode else ", JSON mode refused: plain requests"))
        return f"LLM endpoint {self.base_url}: model {self.model!r}{how}; {ctx}; {call}"


def public_url(url: str) -> str:
    """``url`` without user-info, query or fragment."""
    parts = urlsplit(url)
    netloc = parts.hostname or ""
    if parts.port:
        netloc = f"{netloc}:{parts.port}"
    return urlunsplit((parts.scheme, netloc, parts.path.rstrip("/"), "", ""))


def _root(base: str) -> str:
    """The server's root (``http://host:port``) from an OpenAI base URL (``…/v1``)."""
    b = base.rstrip("/")
    return b[: -len("/v1")] if b.endswith("/v1") else b


def httpx_transport(api_key: str) -> Transport:
    """A :data:`Transport` over the openai package's HTTP client with the bearer key (never in an error text)."""
    from autorobotist.llm.openai_watch import http_client_module

    httpx = http_client_module()

    headers = {"Authorization": f"Bearer {api_key}"}

    def send(method: str, url: str, body: Mapping[str, Any] | None, timeout_s: float) -> HTTPReply:
        try:
            with httpx.Client(timeout=httpx.Timeout(timeout_s), headers=headers, trust_env=True) as c:
                r = c.request(method, url, json=dict(body) if body is not None else None)
                return HTTPReply(r.status_code, r.content[: 1 << 20])
        except httpx.TimeoutException:
            return HTTPReply(0, error=f"no answer within {timeout_s:g} s")
        except httpx.HTTPError as exc:
            cause = exc.__cause__ or exc
            return HTTPReply(0, error=f"{type(cause).__name__}: {cause}")

    return send


def _message(reply: HTTPReply) -> str:
    """The server's error message (OpenAI / vLLM ``{"error": {"message"}}``, FastAPI ``detail``), clipped."""
    obj = reply.json()
    msg: Any = None
    if isinstance(obj, dict):
        err = obj.get("error")
        msg = err.get("message") if isinstance(err, dict) else err
        msg = msg or obj.get("message") or obj.get("detail")
    if not isinstance(msg, str):
        msg = reply.body[:300].decode("utf-8", errors="replace")
    return clip(strip_control(safe_server_text(scrub(msg))), 300)


def _served(obj: Any) -> tuple[list[str], dict[str, Any]]:
    """Model ids of a ``/v1/models`` body and each id's entry."""
    entries = obj.get("data") if isinstance(obj, dict) else None
    if not isinstance(entries, list):
        entries = obj.get("models") if isinstance(obj, dict) else None  # some servers use "models"
    ids: list[str] = []
    by_id: dict[str, Any] = {}
    for e in entries if isinstance(entries, list) else []:
        mid = e.get("id") or e.get("name") or e.get("model") if isinstance(e, dict) else None
        if isinstance(mid, str) and mid:
            ids.append(mid)
            by_id[mid] = e
    return ids, by_id


def _positive_int(value: Any) -> int | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return int(value) if 0 < value < 10**8 else None


def _named_list(models: Sequence[str]) -> str:
    shown = ", ".join(repr(m) for m in models[:_SHOWN_MODELS])
    more = f" and {len(models) - _SHOWN_MODELS} more" if len(models) > _SHOWN_MODELS else ""
    return shown + more


def choose_model(named: str | None, served: Sequence[str], where: str) -> tuple[str, str]:
    """``(model, how)`` for the run; :class:`LLMPreflightError` when the named one is not served or none
    can be chosen.  ``served`` empty means the server does not list its models."""
    if named:
        if served and named not in served:
            hint = f"--llm openai:{served[0]}" if len(served) == 1 else "--llm openai:MODEL with one of them"
            raise LLMPreflightError(f"the LLM server {where} does not serve model {named!r}; it serves "
                                    f"{_named_list(served)} (use {hint})")
        return named, "named" if served else "unlisted"
    if len(served) == 1:
        return served[0], "only served model"
    if DEFAULT_MODEL in served:
        return DEFAULT_MODEL, "default"
    if not served:
        raise LLMPreflightError(f"the LLM server {where} lists no models (GET /v1/models); name the model "
                                "with --llm openai:MODEL")
    raise LLMPreflightError(f"the LLM server {where} serves {len(served)} models ({_named_list(served)}); "
                            "name one with --llm openai:MODEL")


def _context(send: Transport, base: str, model: str, entry: Any, timeout_s: float
             ) -> tuple[int | None, str, list[str]]:
    """The server's context length, where it came from, and warnings (see the module docstring)."""
    if isinstance(entry, dict):
        n = _positive_int(entry.get("max_model_len"))
        if n:
            return n, "vLLM max_model_len", []
        meta = entry.get("meta")
        if isinstance(meta, dict):
            n = _positive_int(meta.get("n_ctx"))
            if n:
                return n, "server n_ctx in /v1/models", []
    root = _root(base)
    props = send("GET", f"{root}/props", None, timeout_s)
    if props.status == 200 and isinstance(props.json(), dict):
        p = props.json()
        gen = p.get("default_generation_settings")
        n = _positive_int(gen.get("n_ctx")) if isinstance(gen, dict) else None
        n = n or _positive_int(p.get("n_ctx"))
        if n:
            return n, "llama.cpp /props n_ctx", []
    version = send("GET", f"{root}/api/version", None, timeout_s)
    if version.status == 200 and isinstance(version.json(), dict) and "version" in version.json():
        show = send("POST", f"{root}/api/show", {"model": model}, timeout_s)
        obj = show.json() if show.status == 200 else None
        if isinstance(obj, dict):
            m = re.search(r"(?m)^\s*num_ctx\s+(\d+)", str(obj.get("parameters") or ""))
            if m and _positive_int(int(m.group(1))):
                return int(m.group(1)), "Ollama num_ctx", []
            info = obj.get("model_info")
            trained = None
            if isinstance(info, dict):
                trained = next((_positive_int(v) for k, v in info.items() if str(k).endswith(".context_length")),
                               None)
            warn = (f"Ollama runs {model!r} with its default context of {OLLAMA_DEFAULT_CONTEXT} tokens"
                    + (f" (the model supports {trained})" if trained else "")
                    + " and cuts longer prompts silently: set OLLAMA_CONTEXT_LENGTH=8192 (or num_ctx in a "
                      "Modelfile) and restart the server, or pass --llm-context")
            return OLLAMA_DEFAULT_CONTEXT, "Ollama default", [warn]
    return None, "", []


def probe(base_url: str, *, api_key: str, model: str | None, context_tokens: int | None = None,
          complete: bool = True, timeout_s: float = 10.0, completion_timeout_s: float = 120.0,
          json_mode: bool = True, transport: Transport | None = None) -> ProbeResult:
    """Check the endpoint at ``base_url`` (an OpenAI base URL, e.g. ``http://127.0.0.1:8000/v1``).

    ``model`` None lets the server's list decide (:func:`choose_model`); ``context_tokens`` is the
    caller's own value (wins over what the server states); ``complete`` False skips the proving
    completion (a dry-run's probe still sends it: it costs a few tokens).  Raises
    :class:`LLMPreflightError` with one line for anything that would leave the run without its model.
    """
    send = transport or httpx_transport(api_key)
    base = base_url.rstrip("/")
    where = public_url(base)
    listing = send("GET", f"{base}/models", None, timeout_s)
    if listing.status == 0:
        raise LLMPreflightError(f"cannot reach the LLM server {where} ({listing.error}); start it, or fix "
                                "OPENAI_BASE_URL (e.g. http://127.0.0.1:8000/v1)")
    if listing.status in (401, 403):
        raise LLMPreflightError(f"the LLM server {where} refused the API key (HTTP {listing.status}: "
                                f"{_message(listing)}); set OPENAI_API_KEY to a key it accepts")
    served: list[str] = []
    entries: dict[str, Any] = {}
    if listing.status == 200:
        served, entries = _served(listing.json())
    elif listing.status not in (404, 405, 501):
        raise LLMPreflightError(f"the LLM server {where} answered GET /v1/models with HTTP {listing.status}: "
                                f"{_message(listing)}")
    chosen_model, how = choose_model(model, served, where)
    warnings: list[str] = []
    if context_tokens is not None:
        ctx, source = context_tokens, "--llm-context"
    else:
        ctx, source, warnings = _context(send, base, chosen_model, entries.get(chosen_model), timeout_s)
    used_json: bool | None = None
    took: float | None = None
    if complete:
        used_json, took = _prove(send, base, where, chosen_model, served, json_mode, completion_timeout_s)
        if json_mode and not used_json:
            warnings.append("the server refuses response_format=json_object: requests go without JSON mode")
    return ProbeResult(where, chosen_model, how, tuple(served), ctx, source, used_json, took, tuple(warnings))


def _prove(send: Transport, base: str, where: str, model: str, served: Sequence[str], json_mode: bool,
           timeout_s: float) -> tuple[bool, float]:
    """Send the tiny completion; ``(JSON mode accepted, seconds)`` or :class:`LLMPreflightError`."""
    body: dict[str, Any] = {"model": model, "messages": [{"role": "user", "content": PROBE_PROMPT}],
                            "max_tokens": PROBE_MAX_TOKENS, "temperature": 0}
    use_json = json_mode
    t0 = time.perf_counter()
    for _ in range(2):
        if use_json:
            body["response_format"] = {"type": "json_object"}
        else:
            body.pop("response_format", None)
        reply = send("POST", f"{base}/chat/completions", body, timeout_s)
        if reply.status == 200:
            obj = reply.json()
            if not isinstance(obj, dict) or not isinstance(obj.get("choices"), list):
                head = clip(reply.body[:80].decode(errors="replace"), 80)
                raise LLMPreflightError(f"the LLM server {where} answered a test completion with something that "
                                        f"is not a chat completion ({head!r})")
            return use_json, time.perf_counter() - t0
        msg = _message(reply)
        if reply.status == 400 and use_json and re.search(r"response_format|json", msg, re.IGNORECASE):
            use_json = False
            continue
        break
    if reply.status == 0:
        raise LLMPreflightError(f"the LLM server {where} did not answer a {PROBE_MAX_TOKENS}-token test completion "
                                f"({reply.error}); is the model still loading? try again, or raise the "
                                "timeout with --llm-timeout")
    if reply.status in (401, 403):
        raise LLMPreflightError(f"the LLM server {where} refused the API key (HTTP {reply.status}: {msg}); set "
                                "OPENAI_API_KEY to a key it accepts")
    if reply.status == 404:
        listed = f"; it serves {_named_list(served)}" if served else ""
        raise LLMPreflightError(f"the LLM server {where} has no model {model!r} (HTTP 404: {msg}){listed}")
    raise LLMPreflightError(f"the LLM server {where} failed a test completion with model {model!r} "
                            f"(HTTP {reply.status}: {msg})")
