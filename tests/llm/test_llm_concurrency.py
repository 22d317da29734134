"""Independent LLM requests answered concurrently (issue 20): ``complete_many`` keeps request order.

The recording layer keeps up to ``concurrency`` requests of a batch in flight when the inner backend
allows it; records are written in request order, numbered in that order, whatever order the answers
come back in.
"""

from __future__ import annotations

import random
import threading
import time

import pytest

from autorobotist.llm import LLMBackend, LLMRequest, LLMResponse, OfflineBackend, OpenAIBackend, RecordingBackend
from autorobotist.llm.base import (
    DEFAULT_CONCURRENCY,
    ERR_UNAVAILABLE,
    LLMConfigError,
    check_concurrency,
    default_concurrency,
)


class SlowEcho(LLMBackend):
    """Answers each prompt with itself after a random sleep; counts how many calls overlap."""

    name = "slow-echo"
    concurrent_calls = True

    def __init__(self, delays: list[float]) -> None:
        super().__init__()
        self.delays = delays
        self._lock = threading.Lock()
        self.in_flight = self.max_in_flight = 0
        self.finished: list[str] = []

    def _complete(self, req: LLMRequest) -> LLMResponse:
        with self._lock:
            self.in_flight += 1
            self.max_in_flight = max(self.max_in_flight, self.in_flight)
        time.sleep(self.delays[int(req.prompt.split()[-1])])
        with self._lock:
            self.in_flight -= 1
            self.finished.append(req.prompt)
        return LLMResponse(text=f"answer to {req.prompt}")


def _reqs(n: int) -> list[LLMRequest]:
    return [LLMRequest("propose", f"prompt {i}", {}, {}) for i in range(n)]


@pytest.mark.parametrize("n", [1, 2, 4, 8])
def test_answers_and_records_come_in_request_order_whatever_order_they_finish(n):
    rng = random.Random(n)
    inner = SlowEcho([rng.uniform(0.0, 0.05) for _ in range(12)])
    records: list[dict] = []
    rec = RecordingBackend(inner, records.append, start_seq=7, concurrency=n)
    resps = rec.complete_many(_reqs(12))
    assert [r.text for r in resps] == [f"answer to prompt {i}" for i in range(12)]
    assert [r["prompt"] for r in records] == [f"prompt {i}" for i in range(12)]
    assert [r["seq"] for r in records] == list(range(7, 19))
    assert inner.max_in_flight == n  # bounded by the setting, and reached
    if n > 2:
        assert inner.finished != [f"prompt {i}" for i in range(12)]  # the answers really came out of order
    assert rec.next_seq == 19


def test_a_batch_is_faster_than_its_calls_one_after_the_other():
    inner = SlowEcho([0.2] * 5)
    rec = RecordingBackend(inner, lambda r: None, concurrency=5)
    t0 = time.perf_counter()
    rec.complete_many(_reqs(5))
    assert time.perf_counter() - t0 < 0.6  # 5 × 0.2 s in sequence would be 1 s


def test_backends_that_are_not_thread_capable_answer_a_batch_in_order():
    inner = SlowEcho([0.0] * 4)
    inner.concurrent_calls = False
    rec = RecordingBackend(inner, lambda r: None, concurrency=4)
    rec.complete_many(_reqs(4))
    assert inner.max_in_flight == 1
    assert not OfflineBackend.concurrent_calls and OpenAIBackend.concurrent_calls


def test_the_base_class_answers_a_batch_one_request_after_the_other():
    inner = SlowEcho([0.0] * 3)
    assert inner.concurrency == 1
    assert [r.text for r in inner.complete_many(_reqs(3))] == [f"answer to prompt {i}" for i in range(3)]
    assert inner.max_in_flight == 1


class Breaker(LLMBackend):
    """Fails every call; the circuit opens at the first failure (as a 401 does), later calls are refused."""

    name = "breaker"
    concurrent_calls = True

    def __init__(self) -> None:
        super().__init__()
        self._lock = threading.Lock()
        self._open = False
        self.started = 0

    @property
    def available(self) -> bool:
        return not self._open

    def _complete(self, req: LLMRequest) -> LLMResponse:
        with self._lock:
            if self._open:
                return LLMResponse(text="", error="LLM backend unavailable", error_kind=ERR_UNAVAILABLE)
            self.started += 1
        time.sleep(0.05)
        with self._lock:
            self._open = True
        return LLMResponse(text="", error="HTTP 401", error_kind="http_error", attempts=1)


def test_requests_refused_once_the_circuit_opened_mid_batch_are_not_recorded():
    inner = Breaker()
    records: list[dict] = []
    rec = RecordingBackend(inner, records.append, concurrency=2)
    resps = rec.complete_many(_reqs(5))
    assert inner.started == 2  # two were in flight when the circuit opened; the others never went out
    assert [r.error_kind for r in resps] == ["http_error", "http_error"] + [ERR_UNAVAILABLE] * 3
    assert [r["prompt"] for r in records] == ["prompt 0", "prompt 1"]
    assert [r["seq"] for r in records] == [0, 1]


def test_a_failing_request_leaves_the_records_before_it_and_raises():
    class Strict(SlowEcho):
        def _complete(self, req: LLMRequest) -> LLMResponse:
            if req.prompt.endswith(" 2"):
                raise LLMConfigError("boom")
            return super()._complete(req)

    records: list[dict] = []
    rec = RecordingBackend(Strict([0.01] * 6), records.append, concurrency=3)
    with pytest.raises(LLMConfigError, match="boom"):
        rec.complete_many(_reqs(6))
    assert [r["prompt"] for r in records] == ["prompt 0", "prompt 1"]


@pytest.mark.parametrize("bad", [0, -1, 65, 2.5, True, "4", None])
def test_bad_concurrency_is_refused_naming_the_setting(bad):
    with pytest.raises(LLMConfigError, match=r"llm_concurrency must be an integer 1\.\.64"):
        check_concurrency(bad)
    with pytest.raises(LLMConfigError):
        RecordingBackend(OfflineBackend(), lambda r: None, concurrency=bad)


def test_the_default_is_concurrent_for_language_models_only():
    assert check_concurrency(4.0) == 4
    assert default_concurrency(True) == DEFAULT_CONCURRENCY == 5
    assert default_concurrency(False) == 1


def test_an_interrupted_batch_returns_at_once_and_starts_no_further_calls():
    class Interrupted(SlowEcho):
        def _complete(self, req: LLMRequest) -> LLMResponse:
            if req.prompt.endswith(" 0"):
                raise KeyboardInterrupt  # as Ctrl-C would end the wait
            return super()._complete(req)

    inner = Interrupted([0.4] * 8)
    rec = RecordingBackend(inner, lambda r: None, concurrency=2)
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        rec.complete_many(_reqs(8))
    assert time.perf_counter() - t0 < 0.3  # not waiting for the 0.4 s call still in flight
    time.sleep(1.0)
    assert len(inner.finished) <= 2  # the calls in flight finished in the background; none started after
