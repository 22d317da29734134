"""Issue 17: the library's evidence stays true under a real model, driven through the openai-compatible
backend on a loopback fake endpoint (tests/llm/fake_openai.py, tests/llm/scripted_model.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "llm"))
from fake_openai import FakeOpenAI
from scripted_model import ScriptedModel

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.llm.openai_backend import OpenAIBackend
from autorobotist.run.loop import EvalSettings, SearchLoop
from autorobotist.search.auto import AgentConfig, AutoRobotist
from autorobotist.skills.library import SkillLibrary
from autorobotist.tasks import get_task

TASK = "Pusher-v0"
COND = "a compact block of soft voxels with actuators spread over the lower rows that pushes forward steadily"


@pytest.fixture(autouse=True)
def _loopback(monkeypatch):
    for name in ("OPENAI_API_KEY", "OPENAI_BASE_URL", "HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY", "http_proxy",
                 "https_proxy", "all_proxy"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")


def seeded_library() -> SkillLibrary:
    """Two skills of the task, each with one positive and one negative rule (ids pos_0 / neg_1 in both), and
    ``walker_frame`` of another task (never shown in this task's prompts)."""
    lib = SkillLibrary()
    for sid, task in (("alpha_block", TASK), ("beta_frame", TASK), ("walker_frame", "Walker-v0")):
        s = lib.add_skill(sid, [task], "block", COND, 0)
        s.new_leaf("positive", "wide_base", "A wide flat base of soft voxels helped the body push.", 0)
        s.new_leaf("negative", "top_heavy", "Rigid mass on top made the body tip over and lose ground.", 0)
    return lib


def scripted_run(model: ScriptedModel, budget: int = 150, seed: int = 0, **backend_opts):
    """An in-memory agent run (debug protocol) whose backend talks HTTP to the scripted fake; returns the
    agent, the candidates it proposed and the eq. 2 updates made (skill, leaf, obs)."""
    spec = get_task(TASK)
    updates: list[tuple[str, str, int]] = []
    original = SkillLibrary.update_targeted_leaf

    def counting(self, skill, leaf_id, obs):
        updates.append((getattr(skill, "skill_id", skill), leaf_id, obs.obs_id))
        return original(self, skill, leaf_id, obs)

    candidates: list = []
    with FakeOpenAI(respond=model) as srv:
        llm = OpenAIBackend("scripted", api_key="sk-test-0123456789", base_url=srv.base_url, env={}, seed=0,
                            timeout_s=5.0, sleep=lambda s: None, **backend_opts)
        agent = AutoRobotist(AgentConfig(size=5), budget, np.random.default_rng(seed), llm, spec.name,
                             spec.description, library=seeded_library(), warn=lambda m: None)
        ask = agent.ask

        def asking():
            out = ask()
            candidates.extend(out)
            return out

        agent.ask = asking  # type: ignore[method-assign]
        SkillLibrary.update_targeted_leaf = counting  # type: ignore[method-assign]
        try:
            p = make_protocol("debug")
            SearchLoop(agent, EvalSettings(spec.name, 5, "debug", p.params(), seed), InlineExecutor()).run()
        finally:
            SkillLibrary.update_targeted_leaf = original  # type: ignore[method-assign]
    return agent, candidates, updates


def test_an_answer_naming_an_unshown_rule_credits_nothing():
    """The scripted model always answers beta_frame / pos_0: only slots whose prompt showed beta_frame (and
    its pos_0) may credit it; alpha_block slots keep their body as an untargeted edit, with the reason."""
    agent, cands, updates = scripted_run(ScriptedModel(target=("beta_frame", "pos_0")))
    by_hash = {c.body.hash: c for c in cands}
    obs = {o.obs_id: o for _, o in agent.library.observations()}
    from autorobotist.design.body import Body

    shown, unshown = 0, 0
    for sid, _leaf, oid in updates:
        meta = by_hash[Body.from_list(obs[oid].child_body).hash].meta
        if meta.get("assigned_skill") == sid:
            shown += 1
        else:
            unshown += 1
    assert unshown == 0, f"{unshown} eq. 2 updates credited to a rule the prompt did not show"
    assert shown > 0, "slots that showed beta_frame/pos_0 still credit it"
    refused = [c for c in cands if c.origin == "llm" and c.meta["assigned_skill"] == "alpha_block"]
    assert refused and all(c.meta["skill"] is None and c.meta["intended_leaf"] is None for c in refused)
    assert all(any("credit refused" in n and "'beta_frame'" in n for n in c.meta["notes"]) for c in refused)
    # L3 keeps the proposal's own attribution (the paper's "proposal attribution") without crediting it
    refused_hashes = {c.body.hash for c in refused}
    kept = [o for o in obs.values() if Body.from_list(o.child_body).hash in refused_hashes]
    assert kept and all(o.proposed_skill is None and o.refused_credit == {"skill": "beta_frame", "leaf": "pos_0"}
                        for o in kept)
    assert all("refused_credit" not in o.to_dict() for o in obs.values() if o.refused_credit is None)
    again = type(agent.library).from_dict(agent.library.to_dict())
    assert {o.obs_id: o.refused_credit for _, o in again.observations()} == {
        o.obs_id: o.refused_credit for o in obs.values()}


def test_attribute_and_eq2_never_reach_a_skill_no_prompt_showed():
    """A model naming ``walker_frame`` (another task's skill) in every answer: Attribute routes nothing to it and
    eq. 2 credits none of its rules."""
    agent, _, updates = scripted_run(ScriptedModel(target=("walker_frame", "pos_0"), attribute_to="walker_frame"),
                                     budget=100)
    walker = agent.library.get("walker_frame")
    assert walker.observations == [] and all(lf.support == 0 for lf in walker.leaves)
    assert not any(sid == "walker_frame" for sid, _, _ in updates)
    assert any("unknown skill id 'walker_frame'" in e.get("reason", "") for e in agent.library.audit)


def test_a_leaf_the_slot_did_not_show_is_not_credited():
    """Under A4 the prompt lists no leaves: a guessed leaf id is dropped (same rule, no special case)."""
    from autorobotist.skills.parse import parse_propose

    text = ('{"designs": [{"slot_index": 0, "body": [[3,3,3,3,3],[3,3,3,3,3],[3,3,3,3,3],[3,3,3,3,3],'
            '[3,3,3,3,4]], "based_on_skill": "alpha_block", "intended_leaf_id": "neg_1"}]}')
    known = {"alpha_block": {"pos_0", "neg_1"}}
    d = parse_propose(text, 1, 5, known, {0: "alpha_block"}, {0: {"pos_0"}}).designs[0]
    assert d.based_on_skill == "alpha_block" and d.intended_leaf_id is None
    assert any("credit refused" in n and "neg_1" in n for n in d.notes)
    assert d.refused_credit == {"leaf": "neg_1"}
    d = parse_propose(text, 1, 5, known, {0: "alpha_block"}, {0: {"pos_0", "neg_1"}}).designs[0]
    assert d.intended_leaf_id == "neg_1" and d.refused_credit is None


def test_a_stored_refused_credit_must_name_a_skill_or_leaf():
    from autorobotist.skills.records import LibraryFormatError, Observation

    base = Observation(0, [[3]], None, "Walker-v0", 5, 1.0, None, None).to_dict()
    assert "refused_credit" not in base
    ok = Observation.from_dict({**base, "refused_credit": {"skill": "beta_frame"}})
    assert ok.refused_credit == {"skill": "beta_frame"}
    for bad in ({}, {"rule": "x"}, {"skill": 3}, "beta_frame"):
        with pytest.raises(LibraryFormatError, match="refused_credit"):
            Observation.from_dict({**base, "refused_credit": bad})


# ----- item 2: a partly failing endpoint is flagged, its upkeep failures are visible, the agent keeps using it ----
def flaky_run(tmp_path, model: ScriptedModel, name: str, budget: int = 250, **backend_opts):
    from autorobotist.run.runner import RunConfig, RunContext, start_run

    p = make_protocol("debug")
    cfg = RunConfig(TASK, 5, "auto", budget, "debug", p.params(), 0, options={"llm": "openai:scripted"})
    with FakeOpenAI(respond=model) as srv:
        llm = OpenAIBackend("scripted", api_key="sk-test-0123456789", base_url=srv.base_url, env={}, seed=0,
                            timeout_s=5.0, sleep=lambda s: None, **backend_opts)
        out = start_run(cfg, tmp_path / name, executor=InlineExecutor(), progress=False, ctx=RunContext(llm=llm))
    assert out.reason == "finished"
    return tmp_path / name


def test_a_one_in_three_failing_endpoint_is_flagged_with_its_upkeep_failures(tmp_path, capsys):
    from autorobotist.cli.main import main
    from autorobotist.report.fallback import run_fallback_share

    model = ScriptedModel(fail_every=3)
    run = flaky_run(tmp_path, model, "flaky")
    fb = run_fallback_share(run)
    assert fb.share is not None and 0.2 < fb.share < 0.5, fb.line()  # near the failing share (1 in 3)
    assert fb.unavailable == 0 and not fb.mostly_ga and fb.flagged
    failed_upkeep = sum(n for op, n in model.failed.items() if op in ("attribute", "add", "diagnose", "merge"))
    assert failed_upkeep > 0 and fb.upkeep_failed >= failed_upkeep
    capsys.readouterr()
    assert main(["show", str(run)]) == 0
    text = capsys.readouterr().out
    assert "WARNING: Path A:" in text and "upkeep calls failed:" in text and "FLAGGED" in text
    assert main(["show", str(run), "--fallback-flag", "0.9"]) == 0
    assert "WARNING" not in capsys.readouterr().out
    assert main(["show", str(run), "--fallback-flag", "2"]) == 2
    assert "--fallback-flag must be a share between 0 and 1" in capsys.readouterr().err
    assert main(["compare", str(run), str(run)]) == 0
    assert "WARNING: A: Path A:" in capsys.readouterr().out
    from autorobotist.report.html import write_report

    html = write_report([run], tmp_path / "report").read_text()
    assert "⚠ fallback" in html and "upkeep calls failed:" in html
    html = write_report([run], tmp_path / "report", fallback_flag=0.9).read_text()
    assert "⚠ fallback" not in html and "upkeep calls failed:" in html
    assert main(["report", str(run), "-o", str(tmp_path / "r2"), "--fallback-flag", "-1"]) == 2


def test_the_circuit_half_opens_after_an_outage_and_the_agent_keeps_using_the_endpoint(tmp_path):
    """A burst of failures opens the circuit (5 in a row); after the cool-down a trial call goes through and
    closes it, so the run is not a GA run for the rest of its budget."""
    from autorobotist.report.fallback import run_fallback_share
    from autorobotist.store import RunStore

    run = flaky_run(tmp_path, ScriptedModel(fail_calls=tuple(range(2, 8))), "burst")
    fb = run_fallback_share(run)
    assert fb.unavailable > 0 and fb.share is not None and fb.share < 0.5, fb.line()
    with RunStore.open(run) as s:
        last = max(r.generation for r in s.evaluations())
        late = [r for r in s.evaluations() if r.generation == last and r.meta.get("path") == "A"]
    assert late and all(r.origin == "llm" for r in late)


def test_tables_and_runs_csv_flag_a_run_above_the_fallback_threshold(tmp_path):
    from autorobotist.experiment.results import write_runs_csv
    from autorobotist.experiment.spec import ExperimentError, ExperimentSpec
    from autorobotist.experiment.tables import RunResult, build_table

    def spec(**extra):
        variants = [{"name": "auto", "method": "auto"}, {"name": "ga", "method": "ga"}]
        return ExperimentSpec.from_dict({"name": "t", "protocol": "debug", "tasks": ["Walker-v0"], "budgets": 50,
                                         "variants": variants, "table": "table1", **extra})

    fit = [0.1 * i for i in range(50)]
    auto = RunResult("k1", "Walker-v0", 5, "auto", 0, "finished", fit, 50, ga_share=0.347, upkeep_share=0.3,
                     upkeep="attribute 3/10; diagnose 3/10")
    res = {("Walker-v0", 5, "auto", 0): auto,
           ("Walker-v0", 5, "ga", 0): RunResult("k2", "Walker-v0", 5, "ga", 0, "finished", fit, 50)}
    md = build_table(spec(), res).markdown()
    assert "⚠ fallback" in md and "mostly GA" not in md
    assert "34.7% of its Path A slots fell back" in md and "30.0% of its library-upkeep calls failed" in md
    assert "(attribute 3/10; diagnose 3/10)" in md and "above the 10% fallback threshold" in md
    write_runs_csv(res, tmp_path / "runs.csv")
    rows = (tmp_path / "runs.csv").read_text().splitlines()
    assert rows[0].endswith("ga_fallback_share,upkeep_failed_share,upkeep_failures,flagged")
    assert rows[1].endswith("0.347,0.3,attribute 3/10; diagnose 3/10,1") and rows[2].endswith(",0")
    assert "⚠" not in build_table(spec(fallback_flag=0.5), res).markdown()
    with pytest.raises(ExperimentError, match="fallback_flag must be a share between 0 and 1"):
        spec(fallback_flag=10)


def test_fixed_heavy_bodies_from_the_endpoint_are_refused_not_repaired():
    """Issue 17, item 3: a model sending bodies with 10 FIXED cells gets no body evaluated as its own and no
    rule credited; each slot falls back to GA with the reason."""
    _, cands, updates = scripted_run(ScriptedModel(fixed_heavy=True), budget=60)
    path_a = [c for c in cands if c.meta.get("path") == "A"]
    assert path_a and all(c.origin == "fallback" for c in path_a)
    assert all("not a local fix" in c.meta["fallback"] for c in path_a)
    assert updates == []
