"""Record every request/response of a backend, and replay a run from those records.

:class:`RecordingBackend` wraps any backend and hands one JSON-able record per call to an injected
``sink(record)`` (the run store provides it; :class:`JsonlSink` appends to a file).
:class:`ReplayBackend` answers from records, matching by (operation, prompt sha256) in recording
order, so a replayed run with the same prompts receives exactly the same texts.
"""

from __future__ import annotations

import json
import logging
import os
import re
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from autorobotist.llm.base import (
    ERR_REPLAY_MISS,
    ERR_UNAVAILABLE,
    LLMBackend,
    LLMConfigError,
    LLMReplayMiss,
    LLMRequest,
    LLMResponse,
    LLMUsage,
    check_concurrency,
    sha256_text,
)
from autorobotist.llm.sanitize import scrub, scrub_text, strip_control

#: File a run folder keeps its records in (``replay:runs/NAME`` reads ``runs/NAME/llm_records.jsonl``).
RECORDS_FILENAME = "llm_records.jsonl"
#: Keys of every record (the run store may add its own).
RECORD_KEYS: tuple[str, ...] = (
    "seq", "request_id", "operation", "prompt", "prompt_sha256", "params", "text", "tokens_in",
    "tokens_out", "latency_s", "cost_usd", "error", "error_kind", "backend", "model",
    "is_language_model", "attempts", "time",
)  # fmt: skip
_SECRET_PARAM = re.compile(r"key|secret|token$|authorization|password", re.IGNORECASE)
_SAFE_PARAMS = {"model", "temperature", "max_tokens", "max_completion_tokens", "top_p", "seed"}

Sink = Callable[[dict[str, Any]], None]
log = logging.getLogger(__name__)


def _scrub(value: str, secrets: Iterable[str]) -> str:
    for s in secrets:
        if s:
            value = value.replace(s, "[REDACTED]")
    return scrub(value)


class RecordingBackend(LLMBackend):
    """Pass-through wrapper that sends one record per call to ``sink``.

    Records hold the keys of :data:`RECORD_KEYS`; ``params`` keeps only sampling parameters, and any
    occurrence of OPENAI_API_KEY (read from ``env``) in text fields is replaced by ``[REDACTED]``.
    ``start_seq`` continues numbering in a resumed run.  Exceptions raised by ``sink`` propagate.

    ``concurrency`` (1..64): :meth:`complete_many` keeps up to that many requests of a batch in flight
    when the inner backend allows it (``concurrent_calls``), fewer while the inner backend's
    :meth:`~autorobotist.llm.base.LLMBackend.concurrency_limit` says the service takes fewer (429 / 503
    answers, queueing).  Records are written by the calling thread
    in request order, numbered in that order, whatever order the answers arrive in; a request the inner
    backend refused because its circuit opened during the batch (``unavailable``, no attempt made) is
    not recorded, as a sequential run never sends it.
    """

    name = "recording"

    def __init__(
        self,
        inner: LLMBackend,
        sink: Sink,
        *,
        start_seq: int = 0,
        env: Mapping[str, str] | None = None,
        concurrency: int = 1,
    ) -> None:
        super().__init__()
        self._concurrency = check_concurrency(concurrency)
        self.inner = inner
        self.sink = sink
        self._seq = start_seq
        self._seq_lock = threading.Lock()
        env = os.environ if env is None else env
        key = env.get("OPENAI_API_KEY", "").strip()
        self._secrets = [key] if len(key) >= 8 else []

    @property
    def label(self) -> str:
        return self.inner.label

    @property
    def is_language_model(self) -> bool:  # type: ignore[override]
        return self.inner.is_language_model

    @property
    def available(self) -> bool:
        return self.inner.available

    @property
    def half_open(self) -> bool:
        return self.inner.half_open

    @property
    def next_seq(self) -> int:
        return self._seq

    @property
    def concurrency(self) -> int:
        return self._concurrency

    def concurrency_limit(self) -> int | None:
        return self.inner.concurrency_limit()

    def complete(self, req: LLMRequest) -> LLMResponse:
        resp = self.inner.complete(req)
        self._record(req, resp)
        return resp

    def complete_many(self, reqs: list[LLMRequest]) -> list[LLMResponse]:
        n = min(self._concurrency, len(reqs))
        if n <= 1 or not self.inner.concurrent_calls:
            return [self.complete(r) for r in reqs]
        # daemon threads: an interrupted run (Ctrl-C) neither waits for calls in flight nor starts new ones
        answers: list[tuple[LLMResponse | None, BaseException | None]] = [(None, None)] * len(reqs)
        done = [threading.Event() for _ in reqs]
        pending = iter(range(len(reqs)))
        take, stop = threading.Lock(), threading.Event()

        gate = threading.Condition()
        active = [0]

        def work() -> None:
            while not stop.is_set():
                with gate:  # no more calls at once than the service takes now (the backend learns it)
                    while active[0] >= (self.inner.concurrency_limit() or n) and not stop.is_set():
                        gate.wait(0.2)
                    active[0] += 1
                with take:
                    i = next(pending, None)
                try:
                    if i is None:
                        return
                    try:
                        answers[i] = (self.inner.complete(reqs[i]), None)
                    except BaseException as exc:  # handed to the calling thread, raised there in request order
                        answers[i] = (None, exc)
                    finally:
                        done[i].set()
                finally:
                    with gate:
                        active[0] -= 1
                        gate.notify_all()

        for k in range(n):
            threading.Thread(target=work, name=f"llm-{k}", daemon=True).start()
        out: list[LLMResponse] = []
        try:
            for i, req in enumerate(reqs):
                done[i].wait()  # in request order: record i is written once answers 0..i are in
                resp, exc = answers[i]
                if exc is not None:
                    raise exc
                assert resp is not None
                if not (resp.error_kind == ERR_UNAVAILABLE and resp.attempts == 0):
                    self._record(req, resp)
                out.append(resp)
        finally:
            stop.set()
        return out

    def _record(self, req: LLMRequest, resp: LLMResponse) -> None:
        with self._seq_lock:
            seq = self._seq
            self._seq += 1
        params = {k: v for k, v in (req.params or {}).items() if k in _SAFE_PARAMS or not _SECRET_PARAM.search(k)}
        record: dict[str, Any] = {
            "seq": seq,
            "request_id": req.request_id,
            "operation": req.operation,
            "prompt": _scrub(req.prompt, self._secrets),
            "prompt_sha256": req.prompt_sha256,
            "params": params,
            "text": _scrub(resp.text, self._secrets),
            "tokens_in": resp.tokens_in,
            "tokens_out": resp.tokens_out,
            "latency_s": resp.latency_s,
            "cost_usd": resp.cost_usd,
            "error": _scrub(resp.error, self._secrets) if resp.error is not None else None,
            "error_kind": resp.error_kind,
            "backend": _scrub(strip_control(resp.backend or self.inner.label), self._secrets),
            "model": _scrub(strip_control(str(resp.model)), self._secrets),
            "is_language_model": self.inner.is_language_model,
            "attempts": resp.attempts,
            "time": time.time(),
        }
        self.sink(record)

    def _complete(self, req: LLMRequest) -> LLMResponse:  # pragma: no cover - complete() is overridden
        return self.inner.complete(req)

    def usage(self) -> LLMUsage:
        return self.inner.usage()

    def state_dict(self) -> dict[str, Any]:
        return {"next_seq": self._seq}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self._seq = int(state.get("next_seq", self._seq))

    def __repr__(self) -> str:
        return f"RecordingBackend({self.inner!r})"


class JsonlSink:
    """A sink appending one JSON line per record to ``path`` (flushed per record)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)

    def __call__(self, record: dict[str, Any]) -> None:
        with self.path.open("a", encoding="utf-8") as fh:
            fh.write(scrub_text(json.dumps(record, ensure_ascii=False)) + "\n")


def load_records(source: str | Path) -> list[dict[str, Any]]:
    """Records from a JSONL file, or from ``<folder>/llm_records.jsonl`` when ``source`` is a folder."""
    p = Path(source)
    if p.is_dir():
        p = p / RECORDS_FILENAME
    if not p.is_file():
        raise LLMConfigError(f"no LLM records at {p}: expected a JSONL file or a run folder holding {RECORDS_FILENAME}")
    out: list[dict[str, Any]] = []
    with p.open(encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as exc:
                raise LLMConfigError(f"{p}:{lineno}: not a JSON record ({exc.msg})") from exc
            if not isinstance(rec, dict):
                raise LLMConfigError(f"{p}:{lineno}: a record must be a JSON object")
            out.append(rec)
    return out


def load_replay_source(source: str | Path) -> list[dict[str, Any]]:
    """Records of a replay source: a run folder (its store), a JSONL records file, or a folder holding
    ``llm_records.jsonl``.  Raises :class:`LLMConfigError` naming the source otherwise."""
    p = Path(source)
    if p.is_dir() and (p / "run.sqlite").exists():
        from autorobotist.store.run import RunStore

        with RunStore.open(p, readonly=True) as s:
            return s.llm_records()
    return load_records(p)


class ReplayBackend(LLMBackend):
    """Answers from recorded responses: one queue per (operation, prompt sha256), in ``seq`` order.

    Recorded errors are replayed too, so the agent takes the same fallback paths.  A request with no
    recorded answer left returns an ``error_kind="replay_miss"`` response, or raises
    :class:`LLMReplayMiss` when ``strict``.  ``records`` is a list of dicts or a path (see
    :func:`load_records`).
    """

    name = "replay"

    def __init__(
        self,
        records: Iterable[Mapping[str, Any]] | str | Path,
        *,
        strict: bool = False,
        source: str | None = None,
    ) -> None:
        super().__init__()
        if isinstance(records, (str, Path)):
            source = source or str(records)
            records = load_records(records)
            if not records:
                raise LLMConfigError(f"{source} holds no LLM records: nothing to replay")
        recs = [dict(r) for r in records]
        for i, r in enumerate(recs):
            if "operation" not in r or not ("prompt_sha256" in r or "prompt" in r):
                raise LLMConfigError(f"record {i} lacks 'operation' and 'prompt_sha256'/'prompt'")
        recs.sort(key=lambda r: (r.get("seq") is None, r.get("seq", 0)))
        self.strict = strict
        self.source = source or "records"
        self._queues: dict[tuple[str, str], deque[dict[str, Any]]] = {}
        for r in recs:
            sha = r.get("prompt_sha256") or sha256_text(str(r["prompt"]))
            self._queues.setdefault((str(r["operation"]), sha), deque()).append(r)
        self._n_records = len(recs)
        self.misses = 0
        """Requests that found no recorded answer (a diverging replay)."""
        self._consumed: dict[str, int] = {}
        self._lock = threading.Lock()
        flags = [bool(r.get("is_language_model", True)) for r in recs]
        self._is_lm = any(flags)
        self._recorded_label = next((str(r["backend"]) for r in recs if r.get("backend")), "unknown backend")

    @property
    def is_language_model(self) -> bool:  # type: ignore[override]
        return self._is_lm

    @property
    def label(self) -> str:
        return f"replay of {self._recorded_label} ({self.source})"

    @property
    def remaining(self) -> int:
        """Recorded responses not yet replayed."""
        with self._lock:
            return sum(len(q) for q in self._queues.values())

    def _complete(self, req: LLMRequest) -> LLMResponse:
        t0 = time.perf_counter()
        sha = req.prompt_sha256
        with self._lock:
            q = self._queues.get((req.operation, sha))
            rec = q.popleft() if q else None
            if rec is not None:
                key = f"{req.operation}:{sha}"
                self._consumed[key] = self._consumed.get(key, 0) + 1
        if rec is None:
            msg = f"no recorded response for operation {req.operation} (prompt sha256 {sha[:16]}...) in {self.source}"
            if self.strict:
                raise LLMReplayMiss(msg)
            with self._lock:
                self.misses += 1
                first = self.misses == 1
            if first:
                log.warning("replay of %s: %s; this run is no longer the recorded one (missing answers fall back "
                            "to GA mutation)", self.source, msg)
            return LLMResponse(text="", error=msg, error_kind=ERR_REPLAY_MISS, latency_s=time.perf_counter() - t0)
        return LLMResponse(
            text=str(rec.get("text") or ""),
            tokens_in=int(rec.get("tokens_in") or 0),
            tokens_out=int(rec.get("tokens_out") or 0),
            latency_s=float(rec.get("latency_s") or 0.0),
            error=rec.get("error"),
            error_kind=rec.get("error_kind"),
            model=str(rec.get("model") or ""),
            cost_usd=float(rec.get("cost_usd") or 0.0),
        )

    def state_dict(self) -> dict[str, Any]:
        """How many records of each ``operation:sha256`` key were consumed (to resume a replay)."""
        with self._lock:
            return {"consumed": dict(self._consumed)}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Skip the records a previous (interrupted) replay already consumed."""
        with self._lock:
            for key, n in dict(state.get("consumed", {})).items():
                op, _, sha = str(key).partition(":")
                q = self._queues.get((op, sha), deque())
                done = self._consumed.get(key, 0)
                for _ in range(max(0, int(n) - done)):
                    if q:
                        q.popleft()
                self._consumed[key] = max(done, int(n))

    def __repr__(self) -> str:
        return f"ReplayBackend(source={self.source!r}, records={self._n_records}, strict={self.strict})"
