"""Issue 12: the agent as the paper describes it (ablations that ablate, eq. 2 on targeted children,
Add reading the pool, no silent GA), on the instant `debug` protocol with injected backends."""

from __future__ import annotations

import json

import numpy as np
import pytest

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.llm import LLMBackend, LLMResponse, make_backend
from autorobotist.run.loop import EvalSettings, SearchLoop
from autorobotist.run.runner import RunConfig, RunContext, resume_run, start_run
from autorobotist.search.auto import AgentConfig, AutoRobotist
from autorobotist.skills.library import SkillLibrary
from autorobotist.store import RunStore
from autorobotist.tasks import get_task

TASK = "Pusher-v0"


class Capture(LLMBackend):
    """Passes requests to ``inner`` and keeps (operation, context, prompt) of each, plus a hook."""

    name = "capture"

    def __init__(self, inner: LLMBackend, hook=None):
        super().__init__()
        self.inner = inner
        self.seen: list[tuple[str, dict, str]] = []
        self.hook = hook

    @property
    def label(self) -> str:
        return self.inner.label

    @property
    def is_language_model(self) -> bool:  # type: ignore[override]
        return self.inner.is_language_model

    @property
    def available(self) -> bool:
        return self.inner.available

    def _complete(self, req):
        self.seen.append((req.operation, json.loads(json.dumps(req.context)), req.prompt))
        if self.hook is not None:
            self.hook(req)
        return self.inner.complete(req)

    def ops(self, op: str) -> list[tuple[dict, str]]:
        return [(c, p) for o, c, p in self.seen if o == op]


def agent_run(llm, budget=100, seed=0, **opts) -> AutoRobotist:
    """An agent run in memory (no store) on the debug protocol."""
    spec = get_task(TASK)
    agent = AutoRobotist(AgentConfig(size=5, **opts), budget, np.random.default_rng(seed), llm, spec.name,
                         spec.description)
    p = make_protocol("debug")
    SearchLoop(agent, EvalSettings(spec.name, 5, "debug", p.params(), seed), InlineExecutor()).run()
    return agent


def cfg(budget=100, seed=0, **opts):
    p = make_protocol("debug")
    return RunConfig(TASK, 5, "auto", budget, "debug", p.params(), seed, options={"llm": "offline", **opts})


# ----- item 1: every ablation ablates, for every backend ---------------------------------------------------
ABLATIONS = {"full": {}, "A1": {"no_diagnose": True}, "A2": {"no_merge": True}, "A3": {"pure_llm": True},
             "A4": {"no_l2l3": True}}


@pytest.fixture(scope="module")
def ablation_runs(tmp_path_factory):
    """Each ablation run into a store with the offline backend, then replayed from its records."""
    out = {}
    for name, opts in ABLATIONS.items():
        d = tmp_path_factory.mktemp(name)
        cap = Capture(make_backend("offline"))
        # the offline model draws from a hash of each prompt, so a wording change re-rolls a run; under A4's
        # wording seed 0's draw never lets Diagnose form a rule (seeds 1 and 2 form 7 and 4), so A4 runs seed 1
        seed = 1 if name == "A4" else 0
        start_run(cfg(budget=150, seed=seed, **opts), d / "rec", executor=InlineExecutor(), progress=False,
                  ctx=RunContext(llm=cap))
        with RunStore.open(d / "rec") as s:
            records = s.llm_records()
        rep = Capture(make_backend("replay:rec", records=records))
        start_run(cfg(budget=150, seed=seed, **opts, llm="replay:rec"), d / "rep", executor=InlineExecutor(),
                  progress=False, ctx=RunContext(llm=rep))
        out[name] = {"offline": (cap, d / "rec"), "replay": (rep, d / "rep")}
    return out


def _leaves_shown(cap: Capture) -> int:
    return sum(len(s["leaves"]) for c, _ in cap.ops("propose") for s in c["slots"])


@pytest.mark.parametrize("backend", ["offline", "replay"])
def test_full_agent_shows_rules_and_history(ablation_runs, backend):
    cap, _ = ablation_runs["full"][backend]
    assert _leaves_shown(cap) > 0 and any(c["history"] for c, _ in cap.ops("propose"))
    assert any("- leaf_id=" in p for _, p in cap.ops("propose"))
    assert cap.ops("diagnose") and cap.ops("merge")


@pytest.mark.parametrize("backend", ["offline", "replay"])
def test_a4_hides_rules_and_history_from_context_prompt_and_records(ablation_runs, backend):
    cap, path = ablation_runs["A4"][backend]
    props = cap.ops("propose")
    assert props and _leaves_shown(cap) == 0
    assert all(c["history"] == [] for c, _ in props)
    assert not any("- leaf_id=" in p or "History 1:" in p for _, p in props)
    with RunStore.open(path) as s:
        recs = [r for r in s.llm_records() if r["operation"] == "propose"]
        evals = s.evaluations()
    assert recs and not any("- leaf_id=" in r["prompt"] for r in recs)
    # no child can claim a rule it was never shown
    assert not any(r.meta.get("intended_leaf") for r in evals if r.origin == "llm")
    # the pipeline itself is intact: Diagnose still forms rules in the library
    assert cap.ops("diagnose")
    lib = SkillLibrary.load(path / "library.json")
    assert any(s.leaves for s in lib.skills.values())


@pytest.mark.parametrize("backend", ["offline", "replay"])
def test_a1_a2_a3_remove_their_component(ablation_runs, backend):
    a1, p1 = ablation_runs["A1"][backend]
    assert not a1.ops("diagnose") and _leaves_shown(a1) == 0
    assert all(not s.leaves for s in SkillLibrary.load(p1 / "library.json").skills.values())
    a2, _ = ablation_runs["A2"][backend]
    assert not a2.ops("merge") and a2.ops("diagnose")
    a3, p3 = ablation_runs["A3"][backend]
    with RunStore.open(p3) as s:
        evals = s.evaluations()
    assert all(r.meta.get("path") == "A" for r in evals if r.generation > 0)
    assert sum(len(c["slots"]) for c, _ in a3.ops("propose")) == sum(1 for r in evals if r.generation > 0)


def test_replay_of_each_ablation_reproduces_it(ablation_runs):
    for name, runs in ablation_runs.items():
        with RunStore.open(runs["offline"][1]) as a, RunStore.open(runs["replay"][1]) as b:
            assert [(r.body_hash, r.fitness) for r in a.evaluations()] == [
                (r.body_hash, r.fitness) for r in b.evaluations()], name
        assert (runs["offline"][1] / "library.json").read_text() == (runs["replay"][1] / "library.json").read_text()


# ----- item 2: eq. 2 sees every edit that targeted a rule ------------------------------------------------------
def test_every_targeted_child_updates_its_rule_wherever_it_is_routed(monkeypatch):
    calls = []
    original = SkillLibrary.update_targeted_leaf

    def counting(self, skill, leaf_id, obs):
        calls.append(obs.obs_id)
        return original(self, skill, leaf_id, obs)

    monkeypatch.setattr(SkillLibrary, "update_targeted_leaf", counting)
    agent = agent_run(make_backend("offline"), budget=200)
    lib = agent.library
    targeted = [o for _, o in lib.observations() if o.proposed_skill and o.intended_leaf]
    assert targeted and sorted(calls) == sorted(o.obs_id for o in targeted)
    where = {o.obs_id: sid for sid, o in lib.observations()}
    elsewhere = [o for o in targeted if where[o.obs_id] != o.proposed_skill]
    assert elsewhere, "some targeted children are routed to another skill or the pool"
    leaf_support = {oid for s in lib.skills.values() for lf in s.leaves for oid in lf.obs_ids}
    assert {o.obs_id for o in elsewhere if o.proposed_skill in lib.skills} <= leaf_support


def test_a1_does_not_update_rules(monkeypatch):
    calls = []
    monkeypatch.setattr(SkillLibrary, "update_targeted_leaf", lambda *a: calls.append(a))
    agent_run(make_backend("offline"), budget=100, no_diagnose=True)
    assert calls == []


# ----- item 3: Add reads the unassigned pool (§3.5) -------------------------------------------------------
@pytest.mark.parametrize("evidence", ["pool", "generation"])
def test_add_evidence(evidence):
    seen = []
    holder = {}

    def hook(req):
        if req.operation == "add":
            pool = {o.obs_id for o in holder["agent"].library.unassigned}
            ids = [o["obs_id"] for o in req.context["high"] + req.context["low"]]
            seen.append((ids, pool))

    cap = Capture(make_backend("offline"), hook)
    spec = get_task(TASK)
    agent = AutoRobotist(AgentConfig(size=5, add_evidence=evidence), 200, np.random.default_rng(1), cap, spec.name,
                         spec.description)
    holder["agent"] = agent
    p = make_protocol("debug")
    SearchLoop(agent, EvalSettings(spec.name, 5, "debug", p.params(), 1), InlineExecutor()).run()
    assert seen
    outside = sum(1 for ids, pool in seen for i in ids if i not in pool)
    if evidence == "pool":
        assert outside == 0
    else:
        assert outside > 0, "with add_evidence=generation, Add also sees attributed observations"


def test_add_evidence_is_checked():
    with pytest.raises(ValueError, match="add_evidence"):
        AgentConfig(add_evidence="all")


# ----- item 4: no silent GA ---------------------------------------------------------------------------
class DiesAfter(LLMBackend):
    """The offline heuristic until ``n`` calls have been made, then unavailable (circuit open)."""

    name = "dies"
    is_language_model = True

    def __init__(self, n: int):
        super().__init__()
        self.inner = make_backend("offline")
        self.n = n

    @property
    def available(self) -> bool:
        return self.n > 0

    def _complete(self, req):
        if self.n <= 0:
            return LLMResponse("", error="circuit open", error_kind="unavailable")
        self.n -= 1
        return self.inner.complete(req)


def test_degraded_run_is_marked_in_show_and_compare(tmp_path, capsys):
    from autorobotist.cli.commands_run import run_summary
    from autorobotist.cli.main import main

    out = start_run(cfg(budget=150), tmp_path / "deg", executor=InlineExecutor(), progress=False,
                    ctx=RunContext(llm=DiesAfter(12)))
    assert out.reason == "finished"
    s = run_summary(tmp_path / "deg")["ga_fallback"]
    assert s["unavailable"] > 0 and s["mostly_ga"] and s["share"] > 0.5
    gens = {g["generation"]: g for g in s["per_generation"]}
    assert gens[max(gens)]["fallback"] == gens[max(gens)]["path_a"]
    assert sum(g["path_a"] for g in gens.values()) == s["path_a"]
    capsys.readouterr()
    assert main(["show", str(tmp_path / "deg")]) == 0
    text = capsys.readouterr().out
    assert "WARNING: Path A:" in text and "MOSTLY GA" in text and "backend was unavailable" in text
    start_run(cfg(budget=150), tmp_path / "ok", executor=InlineExecutor(), progress=False, ctx=RunContext())
    assert main(["compare", str(tmp_path / "deg"), str(tmp_path / "ok")]) == 0
    text = capsys.readouterr().out
    assert "WARNING: A: Path A:" in text and "baseline: Path A:" in text
    from autorobotist.report.html import write_report

    html = write_report([tmp_path / "deg"], tmp_path / "report").read_text()
    assert "Path A → GA" in html and "⚠ mostly GA" in html and "MOSTLY GA" in html


def test_tables_flag_mostly_ga_runs():
    from autorobotist.experiment.spec import ExperimentSpec
    from autorobotist.experiment.tables import RunResult, build_table

    spec = ExperimentSpec.from_dict({"name": "t", "protocol": "debug", "tasks": ["Walker-v0"], "budgets": 50,
                                     "variants": [{"name": "auto", "method": "auto"}, {"name": "ga", "method": "ga"}],
                                     "table": "table1"})
    fit = [0.1 * i for i in range(50)]
    res = {("Walker-v0", 5, "auto", 0): RunResult("k1", "Walker-v0", 5, "auto", 0, "finished", fit, 50, ga_share=0.8),
           ("Walker-v0", 5, "ga", 0): RunResult("k2", "Walker-v0", 5, "ga", 0, "finished", fit, 50)}
    md = build_table(spec, res).markdown()
    assert "⚠ mostly GA" in md and "80% of its Path A slots fell back to GA" in md
    res[("Walker-v0", 5, "auto", 0)].ga_share = 0.1
    assert "mostly GA" not in build_table(spec, res).markdown()


def test_on_llm_failure_stop_stops_and_resumes(tmp_path):
    out = start_run(cfg(budget=150, on_llm_failure="stop"), tmp_path / "s", executor=InlineExecutor(),
                    progress=False, ctx=RunContext(llm=DiesAfter(12)))
    assert out.reason.startswith("stopped: ") and "unavailable" in out.reason and out.evaluations < 150
    with RunStore.open(tmp_path / "s") as s:
        assert s.status == "stopped"
        evals = s.evaluations()
    assert not any(r.meta.get("fallback") == "LLM backend unavailable" for r in evals
                   if r.generation < max(r.generation for r in evals))
    again = resume_run(tmp_path / "s", executor=InlineExecutor(), progress=False,
                       ctx=RunContext(llm=make_backend("offline")))
    assert again.reason == "finished" and again.evaluations == 150


def test_on_llm_failure_is_checked():
    with pytest.raises(ValueError, match="on_llm_failure"):
        AgentConfig(on_llm_failure="retry")


# ----- --prompts DIR ------------------------------------------------------------------------------------
def test_run_with_own_templates_records_their_hashes(tmp_path, capsys):
    from autorobotist.cli.main import main
    from autorobotist.skills.prompts import TemplateSet, load_template

    d = tmp_path / "prompts"
    d.mkdir()
    text = load_template("propose").replace("(fitness = {parent_fitness})", "(fitness={parent_fitness:.3f})")
    (d / "propose.txt").write_text("PAPER-STYLE\n" + text.replace("{body_requirements}", "<BODY_REQUIREMENTS>"))
    argv = ["run", "--task", TASK, "--method", "auto", "--llm", "offline", "--budget", "50", "--protocol", "debug",
            "--executor", "inline", "--quiet", "--prompts", str(d), "--out"]
    assert main([*argv, str(tmp_path / "r")]) == 0
    with RunStore.open(tmp_path / "r") as s:
        meta = json.loads(s.meta("prompt_templates"))
        props = [r["prompt"] for r in s.llm_records() if r["operation"] == "propose"]
    assert meta["source"] == str(d) and meta["overridden"] == ["propose"] and meta["base"] == "paper"
    assert meta["sha256"] == TemplateSet.from_dir(d, "paper").hashes()  # over the paper set (the default profile)
    assert props and all(p.startswith("PAPER-STYLE") and "{" + "parent_fitness" not in p for p in props)
    capsys.readouterr()
    assert main(["show", str(tmp_path / "r")]) == 0
    assert f"prompt templates: {d} (own: propose)" in capsys.readouterr().out
    from autorobotist.report.html import write_report

    html = write_report([tmp_path / "r"], tmp_path / "report").read_text()
    assert 'id="prompt-templates"' in html and f"{d} (own: propose)" in html
    # a bad template is refused at start-up with the fields named, before any run folder exists
    (d / "attribute.txt").write_text("Classify {designs_block} with {skill_list}\n")
    assert main([*argv, str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "attribute.txt" in err and "skill_list" in err and "skills_block" in err
    assert not (tmp_path / "bad").exists()


def test_resume_refuses_changed_templates(tmp_path, stop_after):
    from autorobotist.skills.prompts import TemplateError, load_template

    d = tmp_path / "prompts"
    d.mkdir()
    (d / "merge.txt").write_text(load_template("merge"))
    with pytest.raises(KeyboardInterrupt):
        start_run(cfg(budget=75, prompts=str(d)), tmp_path / "r", executor=InlineExecutor(), progress=False,
                  ctx=RunContext(), observers=[stop_after(30)])
    (d / "merge.txt").write_text("Changed: {skills_full_content}\n")
    with pytest.raises(TemplateError, match="differ from those this run started with"):
        resume_run(tmp_path / "r", executor=InlineExecutor(), progress=False, ctx=RunContext())
    (d / "merge.txt").write_text(load_template("merge"))
    assert resume_run(tmp_path / "r", executor=InlineExecutor(), progress=False, ctx=RunContext()).reason == "finished"


@pytest.mark.parametrize("ablate", [False, True])
def test_a4_for_a_language_model_backend(tmp_path, monkeypatch, ablate):
    """The openai-compatible backend (on a loopback fake endpoint) receives the prompt only: under A4
    the rules of an imported library never reach it, without A4 they do."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "llm"))
    from fake_openai import FakeOpenAI

    from autorobotist.llm.openai_backend import OpenAIBackend

    for name in ("HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY", "http_proxy", "https_proxy", "all_proxy"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    start_run(cfg(budget=150), tmp_path / "src", executor=InlineExecutor(), progress=False, ctx=RunContext())
    src = SkillLibrary.load(tmp_path / "src" / "library.json")
    assert any(s.leaves for s in src.skills.values())
    opts = {"llm": "openai:test-model", "import_library": str(tmp_path / "src"), "no_l2l3": ablate}
    with FakeOpenAI(default="ok") as srv:
        llm = OpenAIBackend("test-model", api_key="sk-test-0123456789", base_url=srv.base_url, env={}, seed=0,
                            timeout_s=5.0)
        start_run(cfg(budget=50, **opts), tmp_path / "t", executor=InlineExecutor(), progress=False,
                  ctx=RunContext(llm=llm))
        sent = [json.dumps(r["body"]["messages"]) for r in srv.requests]
    proposes = [m for m in sent if "Skill assigned to each slot" in m]
    assert proposes
    first = [m for m in sent if "Skills of the imported library" in m]
    assert len(first) == 1  # the cold start of a transfer run
    shown = sum(m.count("- leaf_id=") for m in proposes + first)
    assert (shown == 0) if ablate else (shown > 0)
