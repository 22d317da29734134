"""The bytes of an OpenAI-compatible chat completion: a JSON body or an SSE stream, and length errors.

:func:`parse_completion` reads a whole JSON body; :class:`StreamReader` folds the ``data:`` lines of a
streamed answer (``stream=True``) into the same :class:`Answer`; :func:`length_error` reads the numbers
out of a server's "the prompt does not fit the context" message (vLLM, llama.cpp, llama-cpp-python,
OpenAI), so the backend can send a ``max_tokens`` that fits instead of dropping JSON mode.  Nothing of
a body's shape is trusted: every field is checked before it is used.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import Any

from autorobotist.sanitize import clip, strip_control

#: Token counts a server reports outside 0..this are ignored (estimated from the text instead).
MAX_TOKEN_COUNT = 10**9


class MalformedAnswer(ValueError):
    """An HTTP 200 answer that is not a chat completion we can use (not JSON, wrong shape, too large)."""


@dataclass(frozen=True)
class Answer:
    """The parts of a chat completion the backend uses."""

    text: str
    finish: str | None
    tokens_in: int
    """Prompt tokens the server reported (0: not reported)."""
    tokens_out: int
    """Completion tokens the server reported (0: not reported)."""
    model: str


def count(value: Any) -> int:
    """A reported token count, or 0 when it is missing, not an integer, or absurd."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return 0
    if not math.isfinite(value) or not 0 <= value <= MAX_TOKEN_COUNT:
        return 0
    return int(value)


def _finish(value: Any) -> str | None:
    return clip(strip_control(str(value)), 40) if value is not None else None


def _first_choice(choices: list[Any], part: str, what: str) -> tuple[str | None, Any]:
    """``(content, finish_reason)`` of ``choices[0][part]`` (``message`` of a body, ``delta`` of a stream
    event); :class:`MalformedAnswer` naming ``what`` for a choice or content of the wrong type."""
    first = choices[0]
    if not isinstance(first, dict):
        raise MalformedAnswer(f"{what}'s choices[0] is a {type(first).__name__}, not an object")
    holder = first.get(part)
    content = holder.get("content") if isinstance(holder, dict) else None
    if content is not None and not isinstance(content, str):
        raise MalformedAnswer(f"{what}'s {part} content is a {type(content).__name__}, not a string")
    return content, first.get("finish_reason")


def parse_completion(data: bytes) -> Answer:
    """The parts of a chat-completion body we use; :class:`MalformedAnswer` for anything else.

    HTML served as JSON, ``choices`` that is not a list, non-numeric or huge token counts, a non-string
    ``content`` or ``model`` are all handled here.
    """
    try:
        obj = json.loads(data.decode("utf-8", errors="replace"))
    except (ValueError, RecursionError) as exc:
        head = data[:80].decode("utf-8", errors="replace")
        raise MalformedAnswer(f"answer is not JSON ({type(exc).__name__}); it starts {head!r}") from None
    if not isinstance(obj, dict):
        raise MalformedAnswer(f"answer is a JSON {type(obj).__name__}, not an object")
    choices = obj.get("choices")
    if not isinstance(choices, list):
        raise MalformedAnswer(f"answer's 'choices' is a {type(choices).__name__}, not a list")
    text, finish = "", None
    if choices:
        content, reason = _first_choice(choices, "message", "answer")
        text = content or ""
        finish = _finish(reason)
    usage = obj.get("usage")
    usage = usage if isinstance(usage, dict) else {}
    model = obj.get("model")
    return Answer(text, finish, count(usage.get("prompt_tokens")), count(usage.get("completion_tokens")),
                  model if isinstance(model, str) else "")


class StreamReader:
    """Folds the lines of a server-sent-events answer into an :class:`Answer`.

    Feed each line (``bytes``, without its newline) to :meth:`feed`; :meth:`answer` gives the result
    once ``data: [DONE]`` arrived or the stream ended.  ``max_text_chars`` bounds the text kept (a longer
    answer is refused).  An error event inside the stream (``{"error": …}``) raises
    :class:`MalformedAnswer` with the server's message.
    """

    def __init__(self, max_text_chars: int) -> None:
        self._parts: list[str] = []
        self._size = 0
        self._limit = max_text_chars
        self.finish: str | None = None
        self.tokens_in = 0
        self.tokens_out = 0
        self.model = ""
        self.done = False
        self.events = 0
        """``data:`` events seen (a first event means the server started answering)."""

    def feed(self, line: bytes) -> None:
        text = line.decode("utf-8", errors="replace").strip()
        if not text.startswith("data:"):
            return  # comments (": keep-alive"), "event:" / "id:" lines, blank separators
        payload = text[5:].strip()
        self.events += 1
        if payload == "[DONE]":
            self.done = True
            return
        try:
            obj = json.loads(payload)
        except (ValueError, RecursionError):
            raise MalformedAnswer(f"stream event is not JSON; it starts {payload[:80]!r}") from None
        if not isinstance(obj, dict):
            raise MalformedAnswer(f"stream event is a JSON {type(obj).__name__}, not an object")
        if "error" in obj:
            err = obj["error"]
            msg = err.get("message") if isinstance(err, dict) else err
            raise MalformedAnswer(f"the server reported an error mid-answer: {clip(strip_control(str(msg)), 300)}")
        model = obj.get("model")
        if isinstance(model, str) and model:
            self.model = model
        usage = obj.get("usage")
        if isinstance(usage, dict):
            self.tokens_in = count(usage.get("prompt_tokens")) or self.tokens_in
            self.tokens_out = count(usage.get("completion_tokens")) or self.tokens_out
        choices = obj.get("choices")
        if not isinstance(choices, list) or not choices:
            return
        piece, reason = _first_choice(choices, "delta", "stream event")
        if piece:
            self._size += len(piece)
            if self._size > self._limit:
                raise MalformedAnswer(f"answer text too long: over {self._limit} characters (max_text_chars)")
            self._parts.append(piece)
        if reason is not None:
            self.finish = _finish(reason)

    def answer(self) -> Answer:
        return Answer("".join(self._parts), self.finish, self.tokens_in, self.tokens_out, self.model)


@dataclass(frozen=True)
class LengthError:
    """What a server's length message says: its context and, where stated, the prompt's tokens."""

    context_tokens: int | None
    prompt_tokens: int | None


_LENGTH_WORDS = re.compile(
    r"context length|context window|context size|exceeds? the available context|max_model_len|n_ctx|"
    r"too many tokens|maximum.{0,20}tokens|prompt is too long|reduce the length|tokens? exceed",
    re.IGNORECASE)
_CONTEXT_PATTERNS = (
    re.compile(r"maximum context length is (\d+)", re.IGNORECASE),  # vLLM, OpenAI
    re.compile(r"context window of (\d+)", re.IGNORECASE),  # llama-cpp-python
    re.compile(r"\bn_ctx\W{0,3}(\d+)", re.IGNORECASE),  # llama.cpp's server (JSON fields)
    re.compile(r"context (?:size|length|window) (?:is |of )?\(?(\d+)", re.IGNORECASE),
    re.compile(r"max_model_len\W{0,3}(\d+)", re.IGNORECASE),
)
_PROMPT_PATTERNS = (
    re.compile(r"(\d+) input tokens", re.IGNORECASE),  # vLLM
    re.compile(r"you requested (\d+) tokens \((\d+) in the messages", re.IGNORECASE),  # OpenAI
    re.compile(r"\bn_prompt_tokens\W{0,3}(\d+)", re.IGNORECASE),  # llama.cpp's server (JSON fields)
    re.compile(r"request \((\d+) tokens\) exceeds", re.IGNORECASE),  # llama.cpp's server (message)
    re.compile(r"prompt (?:has|is|of) (\d+) tokens", re.IGNORECASE),
)


def _first_int(patterns: tuple[re.Pattern[str], ...], text: str, group: int = 1) -> int | None:
    for pattern in patterns:
        m = pattern.search(text)
        if m:
            g = m.group(2) if pattern.groups >= 2 else m.group(group)
            n = int(g)
            if 0 < n < 10**8:
                return n
    return None


def length_error(message: str) -> LengthError | None:
    """The numbers of a 400 message that says the prompt plus ``max_tokens`` exceed the context, or None
    when ``message`` is not about length (e.g. a rejected ``response_format``).

    Recognised: vLLM ("This model's maximum context length is 8192 tokens and your request has 9000 input
    tokens"), OpenAI and llama-cpp-python's server ("maximum context length is C tokens. However, you
    requested N tokens (P in the messages, M in the completion)"), llama.cpp's ``llama-server``
    (``exceed_context_size_error`` with ``n_prompt_tokens`` / ``n_ctx``), and other wordings that name the
    context with a number.
    """
    if not _LENGTH_WORDS.search(message):
        return None
    low = message.replace(",", "")
    return LengthError(_first_int(_CONTEXT_PATTERNS, low), _first_int(_PROMPT_PATTERNS, low))


__all__ = ["MAX_TOKEN_COUNT", "Answer", "LengthError", "MalformedAnswer", "StreamReader", "count",
           "length_error", "parse_completion"]
