"""The one place that builds a run's services: the LLM backend, its recording into the run store.

``resolve_config`` fills what a configuration leaves to the environment (the canonical task name,
the default LLM backend spec of an ``auto`` run) before it is stored; ``build_llm`` builds the
backend from its spec (``replay:runs/NAME`` reads that run's store); ``record_llm`` wraps a backend
so every call is written to the run store (independent requests of one batch answered up to the run's
``llm_concurrency`` at once, :func:`llm_concurrency`), and notes the backend and the prompt templates
in the store's meta.
"""

from __future__ import annotations

import json
import sys
from typing import Any

from autorobotist.llm import OFFLINE_LABEL, default_backend_spec, make_backend
from autorobotist.llm.base import LLMBackend, check_concurrency, default_concurrency
from autorobotist.llm.recording import RecordingBackend, load_replay_source
from autorobotist.run.config import RunConfig
from autorobotist.skills.prompts import TemplateError, TemplateSet
from autorobotist.store.run import RunStore
from autorobotist.tasks import get_task

LLM_METHODS = frozenset({"auto"})
"""Methods whose searcher takes an LLM backend (``options["llm"]``)."""


def resolve_config(cfg: RunConfig) -> RunConfig:
    """``cfg`` with the canonical task name and, for an LLM method, the backend spec filled in.

    The spec (never a key) is stored in ``options["llm"]``; the default is ``openai:gpt-5.5`` when
    OPENAI_API_KEY / OPENAI_BASE_URL is set, else the offline heuristic.
    """
    spec = get_task(cfg.task)
    spec.env_id(cfg.size)
    cfg = cfg.with_(task=spec.name) if spec.name != cfg.task else cfg
    if cfg.method in LLM_METHODS and not cfg.options.get("llm"):
        cfg = cfg.with_(options={**cfg.options, "llm": default_backend_spec()})
    return cfg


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

