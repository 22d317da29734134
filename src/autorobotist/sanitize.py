"""Keep secrets, terminal control codes and oversized text out of everything we store or show.

A module of its own below every package that needs it (the run store, the skill library, the report,
the CLI, the LLM backends); it imports nothing of the project.  ``autorobotist.llm.sanitize`` is the
same module under its former name.

Any string that came from an LLM endpoint (answer text, error text, the ``model`` it reports) is
hostile input.  Three helpers cover it:

- :func:`scrub` replaces every registered secret (the API key a backend was built with, and
  OPENAI_API_KEY) and anything key-shaped (``sk-...``, ``Bearer ...``) by ``[REDACTED]``.
  Backends register their key with :func:`register_secret`; the run store, the library writer and
  the HTML report pass everything they write through :func:`scrub_text`, so a key that reached a
  free-text field by any path (JSON escapes included) never reaches the disk.
- :func:`strip_control` removes C0/C1 control characters (ANSI escape sequences included), and the
  Unicode bidirectional overrides, keeping newlines and tabs: for text printed to a terminal.
- :func:`clip` truncates long text to a stated number of characters, saying how much was cut.
"""

from __future__ import annotations

import os
import re
import threading
from collections.abc import Mapping
from typing import Any

REDACTED = "[REDACTED]"
#: Secrets shorter than this are not registered (they would redact ordinary words).
MIN_SECRET_LEN = 8
#: Key-shaped tokens: OpenAI-style keys and bearer tokens.
KEYLIKE = re.compile(r"\b(sk-[A-Za-z0-9_\-*]{6,}|Bearer\s+[A-Za-z0-9_\-.=*]{6,})")
# ESC [ ... final byte (CSI), ESC ] ... BEL/ST (OSC), other two-byte ESC sequences, then single
# control characters (C0 except \t \n, DEL, C1) and the bidi embedding/override/isolate marks.
_CONTROL = re.compile(
    r"\x1b\[[0-?]*[ -/]*[@-~]"
    r"|\x1b\][^\x07\x1b]*(?:\x07|\x1b\\)?"
    r"|\x1b[@-Z\\-_]?"
    r"|[\x00-\x08\x0b-\x1f\x7f-\x9f\u200e\u200f\u202a-\u202e\u2066-\u2069]"
)

_secrets: set[str] = set()
_lock = threading.Lock()


def register_secret(secret: str | None) -> None:
    """Remember ``secret`` (e.g. an API key) so that :func:`scrub` removes it from now on."""
    if secret and len(secret.strip()) >= MIN_SECRET_LEN:
        with _lock:
            _secrets.add(secret.strip())


def _all_secrets(env: Mapping[str, str] | None = None) -> list[str]:
    env = os.environ if env is None else env
    with _lock:
        out = set(_secrets)
    key = env.get("OPENAI_API_KEY", "").strip()
    if len(key) >= MIN_SECRET_LEN:
        out.add(key)
    # longest first, so a secret containing another is removed whole
    return sorted(out, key=len, reverse=True)


def _scrub_plain(text: str, secrets: list[str]) -> str:
    for s in secrets:
        if s in text:
            text = text.replace(s, REDACTED)
    return KEYLIKE.sub(REDACTED, text)


def scrub(text: str, env: Mapping[str, str] | None = None) -> str:
    """``text`` with every known secret and anything key-shaped replaced by ``[REDACTED]``.

    A secret with control characters inside (``sk-RE\\x07AL...``, invisible on a terminal) is found on
    the control-free copy, which is then what is returned (scrubbed)."""
    if not text:
        return text
    secrets = _all_secrets(env)
    out = _scrub_plain(text, secrets)
    if _CONTROL.search(out):
        stripped = _scrub_plain(_CONTROL.sub("", out), secrets)
        if stripped.count(REDACTED) > out.count(REDACTED):
            return stripped
    return out


#: JSON ``\\uXXXX`` escapes of the characters :func:`strip_control` removes (json.dumps writes them so).
_ESCAPED_CONTROL = re.compile(r"\\u(?:00[01][0-9a-fA-F]|007[fF]|00[89][0-9a-fA-F]|200[eEfF]|202[a-eA-E]|206[6-9])"
                              r"|\\[bfnrt]")


def scrub_text(text: str) -> str:
    """:func:`scrub` for serialised JSON / HTML: also catches a secret written with JSON escapes, or with
    escaped control characters inside it."""
    text = scrub(text)
    if "\\" in text:
        secrets = _all_secrets()
        for s in secrets:
            text = re.sub(_escaped_pattern(s), REDACTED, text)
        if _ESCAPED_CONTROL.search(text):
            bare = _ESCAPED_CONTROL.sub("", text)
            found = _scrub_plain(bare, secrets)
            for s in secrets:
                found = re.sub(_escaped_pattern(s), REDACTED, found)
            if found.count(REDACTED) > text.count(REDACTED):
                return found
    return text


def _escaped_pattern(secret: str) -> str:
    """A regex matching ``secret`` with any of its characters written as a JSON ``\\uXXXX`` escape."""
    parts = []
    for c in secret:
        code = f"{ord(c):04x}"
        parts.append(f"(?:{re.escape(c)}|\\\\u(?i:{code}))")
    return "".join(parts)


def scrub_obj(obj: Any) -> Any:
    """A copy of a JSON-able ``obj`` with :func:`scrub` applied to every string (keys included)."""
    if isinstance(obj, str):
        return scrub(obj)
    if isinstance(obj, dict):
        return {scrub_obj(k): scrub_obj(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [scrub_obj(v) for v in obj]
    return obj


def strip_control(text: str) -> str:
    """``text`` without terminal control sequences, control characters or bidi overrides (keeps \\n, \\t)."""
    if not text:
        return text
    return _CONTROL.sub("", text)


def clip(text: str, limit: int) -> str:
    """``text`` cut to at most about ``limit`` characters, with a note of how many were cut."""
    if limit <= 0 or len(text) <= limit:
        return text
    return f"{text[:limit]}… [{len(text) - limit} more characters cut]"


def safe_server_text(text: Any, limit: int = 500) -> str:
    """Server-supplied text fit for a log line or an error message: scrubbed, control-free, clipped."""
    return clip(strip_control(scrub(str(text))), limit)
