"""The Auto-Robotist agent end to end on the instant `debug` protocol with injected LLM backends."""

import json
import re
import sqlite3

import pytest

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.llm import LLMBackend, LLMResponse, make_backend
from autorobotist.run.runner import RunConfig, RunContext, resume_run, start_run
from autorobotist.skills.library import SkillLibrary
from autorobotist.store import RunStore


def cfg(budget=100, seed=0, **opts):
    p = make_protocol("debug")
    return RunConfig("Walker-v0", 5, "auto", budget, "debug", p.params(), seed, options={"llm": "offline", **opts})


def run(tmp_path, name, c, llm=None, **kw):
    ctx = RunContext(llm=llm)
    return start_run(c, tmp_path / name, executor=InlineExecutor(), progress=False, ctx=ctx, **kw)


def evals(path):
    with RunStore.open(path) as s:
        return s.evaluations()


def test_generation_structure_and_library_files(tmp_path):
    out = run(tmp_path, "a", cfg(budget=100))
    assert out.reason == "finished" and out.evaluations == 100
    recs = evals(tmp_path / "a")
    assert len({r.body_hash for r in recs}) == 100
    gen0 = [r for r in recs if r.generation == 0]
    assert len(gen0) == 25 and {r.origin for r in gen0} <= {"llm_init", "init"}
    for g in (1, 2, 3):
        rs = [r for r in recs if r.generation == g]
        path_a = [r for r in rs if r.meta.get("path") == "A"]
        path_b = [r for r in rs if r.meta.get("path") == "B"]
        assert len(path_a) == 15 and len(path_b) == 10
        assert all(r.origin in ("llm", "fallback") for r in path_a)
        assert all(r.meta.get("fallback") for r in path_a if r.origin == "fallback")
        assert all(r.parent for r in rs)
        # the parents are among the 5 best bodies before this generation
        before = sorted((r for r in recs if r.generation < g), key=lambda r: (-r.fitness, r.eval_index))[:5]
        assert {r.parent for r in rs} <= {r.body_hash for r in before}
    # LLM mutations stay within the 1-3 voxel range at 5x5
    assert all(1 <= r.meta["n_changed"] <= 3 for r in recs if r.origin == "llm")
    lib = SkillLibrary.load(tmp_path / "a" / "library.json")
    snaps = sorted((tmp_path / "a" / "library").glob("gen_*.json"))
    assert len(snaps) == 4
    assert lib.skills, "the offline backend should have added at least one skill"
    with RunStore.open(tmp_path / "a") as s:
        assert s.meta("llm_label") == "offline heuristic — no language model"
        recs_llm = s.llm_records()
    ops = {r["operation"] for r in recs_llm}
    assert {"propose_init", "propose", "attribute", "add"} <= ops
    assert all(r["prompt"] and r["text"] for r in recs_llm)


def test_interrupted_auto_run_resumes_exactly(tmp_path, stop_after):
    run(tmp_path, "full", cfg(budget=90, seed=4))
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path, "cut", cfg(budget=90, seed=4), observers=[stop_after(37)])
    resume_run(tmp_path / "cut", executor=InlineExecutor(), progress=False,
               ctx=RunContext(llm=make_backend("offline")))
    a = [(r.eval_index, r.body_hash, r.fitness, r.origin) for r in evals(tmp_path / "full")]
    b = [(r.eval_index, r.body_hash, r.fitness, r.origin) for r in evals(tmp_path / "cut")]
    assert a == b
    la = json.loads((tmp_path / "full" / "library.json").read_text())
    lb = json.loads((tmp_path / "cut" / "library.json").read_text())
    assert la == lb


def test_replay_reproduces_bodies_and_library(tmp_path):
    run(tmp_path, "rec", cfg(budget=80, seed=2))
    c = cfg(budget=80, seed=2, llm=f"replay:{tmp_path / 'rec'}")
    start_run(c, tmp_path / "rep", executor=InlineExecutor(), progress=False)
    a = [(r.body_hash, r.fitness, r.origin) for r in evals(tmp_path / "rec")]
    b = [(r.body_hash, r.fitness, r.origin) for r in evals(tmp_path / "rep")]
    assert a == b
    assert (tmp_path / "rec" / "library.json").read_text() == (tmp_path / "rep" / "library.json").read_text()


class Scripted(LLMBackend):
    """Answers each operation from a list of texts (cycled); records what it was asked."""

    name = "scripted"

    def __init__(self, answers, available=True):
        super().__init__()
        self.answers = answers
        self.asked = []
        self._available = available

    @property
    def available(self):
        return self._available

    def _complete(self, req):
        self.asked.append(req)
        texts = self.answers.get(req.operation, [""])
        text = texts[(len([r for r in self.asked if r.operation == req.operation]) - 1) % len(texts)]
        if text is None:
            return LLMResponse("", error="HTTP 503 from server", error_kind="http")
        return LLMResponse(text)


@pytest.mark.parametrize(
    "propose_text, reason",
    [
        ("this is not json at all", "unusable"),
        ("Sure! Here you go: {\"designs\": [{\"slot_index\": 0, \"body\": [[1, 2], [3, 4]]}]}", "shape"),
        ('{"designs": []}', "no design returned"),
        ('{"designs": [{"slot_index": 0, "body": [[5,5,5,5,5],[5,5,5,5,5],[5,5,5,5,5],[5,5,5,5,5],[5,5,5,5,5]]}]}', ""),
        ("", "unusable"),
        (None, "no LLM answer"),
    ],
)
def test_bad_llm_answers_fall_back_to_ga(tmp_path, propose_text, reason):
    llm = Scripted({"propose_init": ['{"designs": []}'], "propose": [propose_text]})
    out = run(tmp_path, "x", cfg(budget=50), llm=llm)
    assert out.evaluations == 50
    recs = evals(tmp_path / "x")
    gen1 = [r for r in recs if r.generation == 1]
    assert all(r.origin == "fallback" for r in gen1 if r.meta.get("path") == "A")
    slot0 = [r for r in gen1 if r.origin == "fallback" and r.meta["slot"] == 0]
    assert slot0 and all(reason in r.meta["fallback"] for r in slot0)
    gen0 = [r for r in recs if r.generation == 0]
    assert all(r.origin == "init" for r in gen0)  # nothing usable from propose_init: random fill


def test_endpoint_down_for_whole_run_degrades_loudly(tmp_path, capsys):
    llm = Scripted({}, available=False)
    out = run(tmp_path, "down", cfg(budget=60), llm=llm)
    assert out.reason == "finished" and out.evaluations == 60
    assert "unavailable" in capsys.readouterr().err
    assert not llm.asked
    recs = evals(tmp_path / "down")
    assert all(r.origin in ("init", "fallback", "mutation") for r in recs)


def test_duplicate_and_repairable_bodies(tmp_path):
    # the parent itself (duplicate), and a body with one FIXED voxel (repairable to soft)
    llm = make_backend("offline")
    out = run(tmp_path, "o", cfg(budget=60), llm=llm)
    recs = evals(tmp_path / "o")
    parent = recs[0]
    body = [row[:] for row in parent.body]
    fixed = [row[:] for row in parent.body]
    r, c = next((i, j) for i in range(5) for j in range(5) if fixed[i][j] in (1, 2))
    fixed[r][c] = 5
    texts = [json.dumps({"designs": [{"slot_index": 0, "body": body, "based_on_skill": None},
                                     {"slot_index": 1, "body": fixed, "based_on_skill": None},
                                     {"slot_index": 2, "body": fixed, "based_on_skill": "no_such_skill"}]})]
    scripted = Scripted({"propose_init": [json.dumps({"designs": [{"body": parent.body}]})], "propose": texts})
    run(tmp_path, "s", cfg(budget=50), llm=scripted)
    recs = evals(tmp_path / "s")
    g1 = [r for r in recs if r.generation == 1 and r.meta.get("path") == "A"]
    by_slot = {}
    for r in g1:
        by_slot.setdefault(r.meta["slot"], []).append(r)
    reasons = [r.meta.get("fallback", "") for r in g1 if r.origin == "fallback"]
    assert any("identical to the parent" in x or "duplicate" in x for x in reasons)
    # an unknown based_on_skill no longer refuses the body (issue 12, item 6): slot 2 is judged as a
    # body (a duplicate of slot 1 here), not thrown away for the skill name
    assert not any("unknown skill" in x for x in reasons)
    assert any("duplicate" in r.meta.get("fallback", "") for r in by_slot[2])
    assert out.evaluations == 60


def test_ablation_switches(tmp_path):
    pure = run(tmp_path, "pure", cfg(budget=75, pure_llm=True))
    recs = evals(tmp_path / "pure")
    assert all(r.meta.get("path") == "A" for r in recs if r.generation > 0)
    assert pure.evaluations == 75
    run(tmp_path, "nodiag", cfg(budget=125, no_diagnose=True))
    lib = SkillLibrary.load(tmp_path / "nodiag" / "library.json")
    assert all(not s.positive and not s.negative for s in lib.skills.values())
    with RunStore.open(tmp_path / "nodiag") as s:
        assert "diagnose" not in {r["operation"] for r in s.llm_records()}
    run(tmp_path, "nomerge", cfg(budget=100, no_merge=True))
    with RunStore.open(tmp_path / "nomerge") as s:
        assert "merge" not in {r["operation"] for r in s.llm_records()}
    run(tmp_path, "nol2", cfg(budget=100, no_l2l3=True))
    with RunStore.open(tmp_path / "nol2") as s:
        prompts = [r["prompt"] for r in s.llm_records() if r["operation"] == "propose"]
    assert prompts and not any(re.search(r"leaf_id=(pos|neg)_|History 1: child_fitness=", p) for p in prompts)
    assert all("(not shown in this configuration)" in p for p in prompts)
    # the same run without the ablation shows rules and history (so the check above can fail)
    run(tmp_path, "full", cfg(budget=100))
    with RunStore.open(tmp_path / "full") as s:
        full = [r["prompt"] for r in s.llm_records() if r["operation"] == "propose"]
    assert any(re.search(r"leaf_id=(pos|neg)_", p) for p in full)
    assert any("History 1: child_fitness=" in p for p in full)


def test_api_key_never_stored(tmp_path, monkeypatch):
    secret = "sk-test-SECRET123-do-not-store"
    monkeypatch.setenv("OPENAI_API_KEY", secret)
    # a backend that fails like an endpoint rejecting the key, echoing it back in the error text
    llm = Scripted({"propose_init": [None]})
    run(tmp_path, "k", cfg(budget=30), llm=llm)
    data = b"".join(p.read_bytes() for p in (tmp_path / "k").rglob("*") if p.is_file())
    assert secret.encode() not in data
    db = sqlite3.connect(tmp_path / "k" / "run.sqlite")
    assert secret not in json.dumps(db.execute("select * from meta").fetchall())


def test_openai_endpoint_down_for_whole_run(tmp_path, monkeypatch, capsys):
    """The real OpenAI backend pointed at a closed loopback port: the run degrades to GA, loudly."""
    import socket

    from autorobotist.llm.openai_backend import OpenAIBackend

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed once the socket is released
    secret = "sk-test-SECRET123-never-store"
    monkeypatch.setenv("OPENAI_API_KEY", secret)
    llm = OpenAIBackend("test-model", api_key=secret, base_url=f"http://127.0.0.1:{port}/v1",
                        sleep=lambda s: None, max_retries=1, timeout_s=2)
    out = run(tmp_path, "down", cfg(budget=75), llm=llm)
    assert out.reason == "finished" and out.evaluations == 75
    assert "unavailable" in capsys.readouterr().err.lower()
    recs = evals(tmp_path / "down")
    assert all(r.origin in ("init", "fallback", "mutation") for r in recs)
    with RunStore.open(tmp_path / "down") as s:
        records = s.llm_records()
    assert records and all(r["error"] for r in records)
    # the circuit opens after 5 consecutive failures; then one trial per 5 refused calls (issue 17: it
    # half-opens), the refused calls recorded without reaching the server
    sent = [r for r in records if r["attempts"]]
    refused = [r for r in records if not r["attempts"]]
    assert refused and all(r["error_kind"] == "unavailable" for r in refused)
    assert len(sent) <= 5 + len(refused) // 5 + 1
    data = b"".join(p.read_bytes() for p in (tmp_path / "down").rglob("*") if p.is_file())
    assert secret.encode() not in data
