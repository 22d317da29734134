"""The former home of :mod:`autorobotist.sanitize` (secret scrubbing, control-character stripping,
clipping), which now lives below the run store and the LLM backends alike; this name stays importable."""

from autorobotist.sanitize import (
    KEYLIKE,
    MIN_SECRET_LEN,
    REDACTED,
    clip,
    register_secret,
    safe_server_text,
    scrub,
    scrub_obj,
    scrub_text,
    strip_control,
)

__all__ = [
    "KEYLIKE",
    "MIN_SECRET_LEN",
    "REDACTED",
    "clip",
    "register_secret",
    "safe_server_text",
    "scrub",
    "scrub_obj",
    "scrub_text",
    "strip_control",
]
