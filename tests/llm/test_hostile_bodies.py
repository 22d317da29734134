"""A whole agent run against an endpoint that writes huge numbers into bodies finishes its budget (issue 21).

Before the fix a voxel of ``10**30`` in a Propose answer raised ``TypeError`` in ``Body`` and the run
died at 0 evaluations ("internal error", exit 1), and so did its resume.  The loopback server answers
every call with designs whose bodies hold huge integers, huge floats, numeric strings of hundreds of
digits, NaN and nested lists, plus a few legal bodies; the run must finish, record the rejections,
and replay exactly.
"""

from __future__ import annotations

import json

from fake_openai import FakeOpenAI

from autorobotist.cli.main import main
from autorobotist.store import RunStore

BIG = "1" + "0" * 400


def _grid(value: object) -> list[list[object]]:
    return [[value if (r + c) % 2 == 0 else 3 for c in range(5)] for r in range(5)]


def _legal(i: int) -> list[list[int]]:
    return [[(i + r * 5 + c) % 3 + 2 for c in range(5)] for r in range(5)]


HOSTILE_BODIES: list[object] = [
    _grid(10**30), _grid(-(10**30)), _grid(1e30), _grid(1e308), _grid(BIG), _grid(BIG + ".0"),
    _grid("1" * 5000), _grid(2**64), _grid(True), _grid([1, 2]), _grid("abc"), _grid(None),
    _grid("NaN-marker"), [" ".join([BIG] * 5)] * 5, "\n".join([" ".join(["9" * 30] * 5)] * 5), [[10**30] * 25],
]


def _answer(k: int) -> str:
    """Answer ``k``: every third design legal, the others hostile bodies, rotated so that each is tried."""
    n = len(HOSTILE_BODIES)
    designs = [{"slot_index": i, "reasoning": "huge", "based_on_skill": None,
                "body": _legal(i + k) if i % 3 == 2 else HOSTILE_BODIES[(2 * k + i - i // 3) % n]}
               for i in range(25)]
    return json.dumps({"designs": designs}).replace('"NaN-marker"', "NaN")


def _run(out, llm: str, base_url: str | None, monkeypatch) -> int:
    if base_url is not None:
        monkeypatch.setenv("OPENAI_BASE_URL", base_url)
        monkeypatch.setenv("OPENAI_API_KEY", "sk-test-hostile-bodies-0000")
    return main(["run", "--task", "walker", "--budget", "75", "--method", "auto", "--llm", llm,
                 "--llm-retries", "0", "--protocol", "debug", "--executor", "inline", "--quiet", "--no-cache",
                 "--out", str(out)])


def test_huge_numbers_in_bodies_never_stop_an_agent_run(tmp_path, monkeypatch, capsys):
    script = [("ok", _answer(k)) for k in range(40)]
    with FakeOpenAI(script, default=("ok", _answer(0))) as srv:
        code = _run(tmp_path / "r", "openai:test-model", srv.base_url, monkeypatch)
        served = srv.n_requests
    err = capsys.readouterr().err
    assert code == 0 and "internal error" not in err, err
    with RunStore.open(tmp_path / "r", readonly=True) as s:
        assert s.status == "finished" and s.n_evaluations() == 75
        evals = s.evaluations()
        records = s.llm_records()
    assert served >= 2 and len(records) == served
    assert all(not r["error"] for r in records)  # every answer arrived; its bodies were judged one by one
    origins = {e.origin for e in evals}
    assert {"llm_init", "llm", "fallback"} <= origins, origins  # the legal bodies were evaluated
    refusals = " | ".join(str(e.meta.get("fallback")) for e in evals if e.origin == "fallback")
    for why in ("small integers", "an integer of 1329 bits", "must be integers, got '1111", "got True",
                "got [1, 2]", "got None"):
        assert why in refusals, why  # each refusal is recorded as the reason of the fallback

    # replaying the recorded answers gives the same run
    monkeypatch.delenv("OPENAI_BASE_URL")
    assert _run(tmp_path / "replayed", f"replay:{tmp_path / 'r'}", None, monkeypatch) == 0
    with RunStore.open(tmp_path / "replayed", readonly=True) as s:
        again = s.evaluations()
    assert [(e.body_hash, e.fitness, e.origin) for e in again] == [(e.body_hash, e.fitness, e.origin) for e in evals]
