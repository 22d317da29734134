"""The one place that builds a run's services: the LLM backend, its recording into the run store.

``resolve_config`` fills what a configuration leaves to the environment (the canonical task name,
the default LLM backend spec of an ``auto`` run) before it is stored; ``preflight_llm`` checks an
OpenAI-compatible endpoint before anything is written (:mod:`autorobotist.llm.preflight`) and
``apply_probe`` writes what it settled (the model, the server's context) into the configuration and
the backend's options; ``build_llm`` builds the
backend from its spec (``replay:runs/NAME`` reads that run's store); ``record_llm`` wraps a backend
so every call is written to the run store (independent requests of one batch answered up to the run's
``llm_concurrency`` at once, :func:`llm_concurrency`), and notes the backend and the prompt templates
in the store's meta.
"""

from __future__ import annotations

import json
import sys
import threading
from collections.abc import Mapping
from typing import Any
from urllib.parse import urlsplit

from autorobotist.llm import OFFLINE_LABEL, default_backend_spec, make_backend
from autorobotist.llm.base import LLMBackend, check_concurrency, default_concurrency
from autorobotist.llm.openai_backend import OPENAI_API_URL, resolve_endpoint
from autorobotist.llm.preflight import ProbeResult, Transport, probe
from autorobotist.llm.recording import RecordingBackend, load_replay_source
from autorobotist.run.config import RunConfig
from autorobotist.skills.prompts import TemplateError, TemplateSet
from autorobotist.store.run import RunStore
from autorobotist.tasks import get_task

LLM_METHODS = frozenset({"auto"})
"""Methods whose searcher takes an LLM backend (``options["llm"]``)."""


def resolve_config(cfg: RunConfig) -> RunConfig:
    """``cfg`` with the canonical task name and, for an LLM method, the backend spec filled in.

    The spec (never a key) is stored in ``options["llm"]``; the default is ``openai`` (the model the
    server serves, settled by :func:`preflight_llm`) when OPENAI_BASE_URL is set, ``openai:gpt-5.5``
    when only OPENAI_API_KEY is, else the offline heuristic.  A replay run fits its prompts to the
    context of the run it replays (``llm_context``), so its prompts are the recorded ones.
    """
    spec = get_task(cfg.task)
    spec.env_id(cfg.size)
    cfg = cfg.with_(task=spec.name) if spec.name != cfg.task else cfg
    if cfg.method in LLM_METHODS and not cfg.options.get("llm"):
        cfg = cfg.with_(options={**cfg.options, "llm": default_backend_spec()})
    spec_text = str(cfg.options.get("llm") or "")
    if cfg.method in LLM_METHODS and spec_text.startswith("replay:") and "llm_context" not in cfg.options:
        context = _replayed_context(spec_text.partition(":")[2])
        if context:
            cfg = cfg.with_(options={**cfg.options, "llm_context": context})
    return cfg


def _replayed_context(source: str) -> int | None:
    """The ``llm_context`` of the run a replay reads (None: a records file, or a run that had none)."""
    from pathlib import Path

    path = Path(source)
    if not (path / "run.sqlite").exists():
        return None
    try:
        with RunStore.open(path, readonly=True) as store:
            value = (store.config.get("options") or {}).get("llm_context")
    except Exception:  # the replay backend reports an unreadable source itself
        return None
    return int(value) if isinstance(value, int) and not isinstance(value, bool) else None


_PROBED: dict[tuple[Any, ...], ProbeResult] = {}
_PROBED_LOCK = threading.Lock()


def endpoint(env: Mapping[str, str] | None = None) -> tuple[str, str]:
    """``(base_url, api_key)`` the openai backend would use (:func:`~autorobotist.llm.openai_backend.resolve_endpoint`;
    the OpenAI API's URL when OPENAI_BASE_URL is not set)."""
    base, key = resolve_endpoint(env=env)
    return base or OPENAI_API_URL, key


def preflight_llm(spec: str, llm_options: Mapping[str, Any] | None = None, *, complete: bool = True,
                  env: Mapping[str, str] | None = None, transport: Transport | None = None,
                  fresh: bool = False) -> ProbeResult | None:
    """Probe the endpoint of an ``openai`` spec (None for other backends), once per process and endpoint.

    ``llm_options`` may hold ``context_tokens`` (the user's ``--llm-context``), ``timeout_s`` and
    ``json_mode``; ``complete`` False skips the proving completion; ``fresh`` ignores an earlier probe.
    Raises :class:`autorobotist.llm.preflight.LLMPreflightError` (one line) when the run could not get
    its model."""
    if not spec.startswith("openai"):
        return None
    opts = dict(llm_options or {})
    base, key = endpoint(env)
    named = spec.partition(":")[2].strip() or None
    context = opts.get("context_tokens")
    cache_key = (base, key, named, context, complete)
    with _PROBED_LOCK:
        if not fresh and cache_key in _PROBED:
            return _PROBED[cache_key]
    timeout = float(opts.get("timeout_s") or 60.0)
    result = probe(base, api_key=key, model=named, context_tokens=context, complete=complete,
                   timeout_s=min(10.0, timeout), completion_timeout_s=max(timeout, 30.0),
                   json_mode=bool(opts.get("json_mode", True)), transport=transport)
    with _PROBED_LOCK:
        _PROBED[cache_key] = result
    return result


def forget_probes() -> None:
    """Drop the remembered probes (a server restarted with another model: probe it again)."""
    with _PROBED_LOCK:
        _PROBED.clear()


def apply_probe(cfg: RunConfig, result: ProbeResult | None, llm_options: Mapping[str, Any] | None = None,
                *, new_run: bool = True) -> tuple[RunConfig, dict[str, Any]]:
    """The configuration and backend options that follow from a probe.

    A new run stores the model the probe settled (``options["llm"] = "openai:MODEL"``), the endpoint's
    host (``llm_host``, no credentials) and the context its prompts are fitted to (``llm_context``);
    a resumed run keeps its stored configuration.  The backend gets the context (for ``max_tokens``) and
    JSON mode off when the server refused it."""
    opts = dict(llm_options or {})
    if result is None:
        return cfg, opts
    if result.context_tokens and "context_tokens" not in opts:
        opts["context_tokens"] = int(result.context_tokens)
    if result.json_mode is False:
        opts["json_mode"] = False
    if new_run:
        parts = urlsplit(result.base_url)
        host = f"{parts.hostname}:{parts.port}" if parts.port else str(parts.hostname)
        new = {**cfg.options, "llm": f"openai:{result.model}", "llm_host": host}
        if opts.get("context_tokens") and "llm_context" not in cfg.options:
            new["llm_context"] = int(opts["context_tokens"])
        cfg = cfg.with_(options=new)
    return cfg, opts


def build_llm(spec: str, announce: bool = False, llm_options: dict[str, Any] | None = None) -> LLMBackend:
    """The backend for ``spec``; ``replay:runs/NAME`` reads that run's LLM records from its store,
    ``llm_options`` (timeouts, retries, per-call deadline: :class:`autorobotist.llm.OpenAIConfig`
    fields) configure an openai backend."""
    if spec.startswith("replay:"):
        backend = make_backend(spec, records=load_replay_source)
    elif spec.startswith("openai"):
        backend = make_backend(spec, **dict(llm_options or {}))
    else:
        backend = make_backend(spec)
    if announce:
        tag = "" if backend.is_language_model or OFFLINE_LABEL in backend.label else f"  [{OFFLINE_LABEL}]"
        print(f"LLM backend: {backend.label}{tag}", file=sys.stderr)
    return backend


def llm_concurrency(options: dict[str, Any], llm: LLMBackend) -> int:
    """The run's ``llm_concurrency`` option, checked (an integer 1..64); unset: 5 for a language-model
    backend, 1 for a heuristic one (:func:`autorobotist.llm.base.default_concurrency`).

    It decides how the agent sends a generation's Propose calls (1: one parent after the other, as
    before it existed; 2 or more: one batch, see ``docs/agent.md``), so it is part of the run's
    configuration and a resume keeps it."""
    value = options.get("llm_concurrency")
    return default_concurrency(llm.is_language_model) if value is None else check_concurrency(value)


def record_llm(llm: LLMBackend, store: RunStore, spec: str, templates: TemplateSet,
               generation: Any, concurrency: int = 1) -> RecordingBackend:
    """``llm`` wrapped so every call goes to ``store`` (numbered on from the records already there);
    ``concurrency``: requests of one batch in flight at once (records still in request order).

    ``generation()`` gives the generation a record belongs to (None before the searcher exists).
    A resumed run must keep the prompt templates it started with (sha256 in meta ``prompt_templates``).
    """
    recorded = store.meta("prompt_templates")
    if recorded is not None and json.loads(recorded).get("sha256") != templates.hashes():
        raise TemplateError(f"the prompt templates of {templates.source} differ from those this run started "
                            "with (sha256 in the run's meta 'prompt_templates'); a run keeps its templates")
    store.set_meta("prompt_templates", templates.describe())
    start = len(store.llm_records())

    def sink(record: dict[str, Any]) -> None:
        store.write_llm_record(record, generation())

    wrapped = RecordingBackend(llm, sink, start_seq=start, concurrency=concurrency)
    store.set_meta("llm_backend", spec)
    store.set_meta("llm_label", wrapped.label)
    store.set_meta("llm_is_language_model", "1" if wrapped.is_language_model else "0")
    return wrapped

