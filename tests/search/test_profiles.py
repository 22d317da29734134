"""Agent profiles (``paper`` / ``auto+``) and the switches they set: each switch changes what it names and
nothing else, a configuration without a profile runs as before (``auto+``'s values), and the profile is
recorded with the run."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import asdict

import numpy as np
import pytest

from autorobotist.cli.main import main
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.llm import make_backend
from autorobotist.run.config import RunConfig, RunContext
from autorobotist.run.searchers import UnknownOptionError, build_searcher, check_options, profile_options
from autorobotist.search.auto import STATE_DEFAULTS, AgentConfig, AutoRobotist, Transfer
from autorobotist.search.profiles import PROFILE_SWITCHES, UNNAMED, apply_profile, profile_text
from autorobotist.skills.library import L1, Skill, SkillLibrary
from autorobotist.store import RunStore

BODY = [[3, 3, 3, 3, 3], [3, 0, 0, 0, 3], [3, 0, 0, 0, 3], [3, 0, 0, 0, 3], [3, 0, 0, 0, 3]]
CONDITION = "a rigid top beam carried by two actuated legs standing at the outer columns of the body"
#: The keys of an agent's stored config before the profile switches existed.
OLD_STATE_KEYS = {"size", "pop_size", "path_a", "elite_k", "mutation_range", "temperature", "model", "delta_max",
                  "reattribution_threshold", "add_contrast", "history_limit", "diagnose_limit", "no_diagnose",
                  "no_merge", "pure_llm", "no_l2l3", "prior_only_generations", "elite_inject", "reference",
                  "mutation_rate", "add_evidence", "on_llm_failure", "prompts"}


def _agent(config: AgentConfig, library: SkillLibrary | None = None, transfer: Transfer | None = None,
           llm=None) -> AutoRobotist:
    return AutoRobotist(config, 100, np.random.default_rng(0), llm or make_backend("offline"), "Walker-v0",
                        library=library, transfer=transfer)


def _build(**options) -> AutoRobotist:
    p = make_protocol("debug")
    cfg = RunConfig("Walker-v0", 5, "auto", 50, "debug", p.params(), 0, options={"llm": "offline", **options})
    agent = build_searcher(cfg, RunContext(llm=make_backend("offline")))
    assert isinstance(agent, AutoRobotist)
    return agent


def _skill(skill_id: str = "frame", imported: bool = False) -> Skill:
    return Skill(skill_id, ["Walker-v0"], L1("frame", CONDITION), imported=imported)


def _contested_library() -> SkillLibrary:
    """A skill with a positive rule whose evidence runs against it (ḡ < 0, support 5) and a claim held with
    both polarities."""
    lib = SkillLibrary()
    s = _skill()
    lib.skills[s.skill_id] = s
    bad = s.new_leaf("positive", "tall_legs", "long legs under the beam", 0)
    for i in range(5):
        bad.add_evidence(i, -0.5)
    good = s.new_leaf("positive", "wide_base", "legs set far apart", 0)
    good.add_evidence(10, 0.8)
    neg = s.new_leaf("negative", "wide_base", "legs set far apart", 0)
    neg.add_evidence(11, -0.1)
    return lib


# ----- the profiles ------------------------------------------------------------------------------
def test_the_agents_defaults_are_unnamed_and_paper_differs_from_auto_plus_in_every_switch():
    defaults = AgentConfig()
    for key, value in PROFILE_SWITCHES["auto+"].items():
        assert getattr(defaults, key) == UNNAMED[key], key
        assert PROFILE_SWITCHES["paper"][key] != value, key
    assert set(PROFILE_SWITCHES["paper"]) == set(PROFILE_SWITCHES["auto+"]) == set(UNNAMED)
    assert {k for k in UNNAMED if UNNAMED[k] != PROFILE_SWITCHES["auto+"][k]} == {"fold_duplicates"}


def test_a_profile_fills_only_the_switches_the_options_leave_unset():
    assert apply_profile({"llm": "offline"}) == {"llm": "offline"}
    got = apply_profile({"profile": "paper", "fold_claims": True, "history_limit": 20})
    assert got == {**PROFILE_SWITCHES["paper"], "profile": "paper", "fold_claims": True, "history_limit": 20}
    assert profile_text({"profile": "paper", "fold_claims": True}) == "paper; fold_claims=True"
    assert profile_text({}) == "auto+; fold_duplicates=False"
    assert profile_text({"profile": "auto+"}) == "auto+"
    assert profile_text({"fold_duplicates": True}) == "auto+"
    with pytest.raises(ValueError, match="profile must be one of"):
        apply_profile({"profile": "paper2"})


@pytest.mark.parametrize(("key", "value"), [("profile", "careful"), ("prompt_set", "mine"),
                                            ("prior_only_counts", "both"), ("fold_claims", "yes")])
def test_switch_values_are_checked_before_a_run_exists(key, value):
    with pytest.raises(UnknownOptionError, match=key):
        check_options("auto", {key: value})
    check_options("auto", {"profile": "paper", "history_limit": None, "prompt_set": "paper"})


def test_paper_build_uses_the_paper_set_and_its_switches():
    paper, plus, old = _build(profile="paper"), _build(profile="auto+"), _build()
    assert paper.templates.base == "paper" and paper.templates.source == "paper"
    assert plus.templates.hashes() == old.templates.hashes() != paper.templates.hashes()
    assert (paper.library.switches.contest_rules, paper.library.switches.fold_claims) == (False, False)
    assert (old.library.switches.contest_rules, old.library.switches.fold_claims) == (True, True)
    # a configuration without a profile is auto+ in everything the agent does but folding duplicate rules
    assert {**asdict(plus.config), "profile": None, "fold_duplicates": False} == asdict(old.config)
    assert [a.library.switches.fold_duplicates for a in (plus, old, paper)] == [True, False, False]
    # one improvement on in the paper profile: only that switch changes
    one = _build(profile="paper", fold_claims=True)
    assert {k for k, v in asdict(one.config).items() if v != asdict(paper.config)[k]} == {"fold_claims"}


# ----- each switch ----------------------------------------------------------------------------------
def test_history_limit_none_shows_the_whole_history():
    parent = {"hash": "p", "body": BODY, "fitness": 1.0}
    entries = [{"child_body": BODY, "child_fitness": float(i), "voxel_diff": []} for i in range(20)]
    shown = {}
    for limit in (12, None):
        agent = _agent(AgentConfig(history_limit=limit))
        agent.history["p"] = list(entries)
        ctx, _ = agent._propose_context(parent, 3, [])
        shown[limit] = [h["child_fitness"] for h in ctx["history"]]
    assert shown[12] == [float(i) for i in range(19, 7, -1)]
    assert shown[None] == [float(i) for i in range(19, -1, -1)]


@pytest.mark.parametrize(("counts", "prior_only"), [("generations", [0, 1, 2, 3, 4]), ("propose", [0, 1, 2, 3, 4, 5])])
def test_k_counts_generations_or_propose_generations(counts, prior_only):
    lib = SkillLibrary()
    for s in (_skill("imported_frame", imported=True), _skill("native_frame")):
        lib.skills[s.skill_id] = s
    agent = _agent(AgentConfig(prior_only_counts=counts), lib, Transfer("src", 5))
    window = []
    for gen in range(8):
        agent.generation = gen
        if {s.skill_id for s in agent._skills()} == {"imported_frame"}:
            window.append(gen)
    assert window == prior_only
    # Propose generations that are prior-only: K = 5 for the paper, 4 when generation 0 counts
    assert len([g for g in window if g > 0]) == (5 if counts == "propose" else 4)


class _Capture:
    """Collects the requests an offline backend answers."""

    def __init__(self):
        self.inner = make_backend("offline")
        self.requests = []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def complete(self, req):
        self.requests.append(req)
        return self.inner.complete(req)


@pytest.mark.parametrize("init_context", [True, False])
def test_transfer_cold_start_context_or_the_plain_template(init_context):
    lib = SkillLibrary()
    s = _skill("imported_frame", imported=True)
    s.new_leaf("positive", "wide_base", "legs set far apart", 0)
    lib.skills[s.skill_id] = s
    llm = _Capture()
    agent = _agent(AgentConfig(transfer_init_context=init_context, reference=True), lib,
                   Transfer("src", 10, [{"body": [[3] * 10] * 10, "fitness": 2.0}]), llm)
    agent.ask()
    (req,) = [r for r in llm.requests if r.operation == "propose_init"]
    assert ("transfer" in req.context) == init_context
    assert ("skills" in req.context) == init_context
    assert bool(req.context.get("reference_bodies")) == init_context
    assert ("=== Transfer context ===" in req.prompt) == init_context
    assert ("imported_frame" in req.prompt) == init_context


def test_contested_rules_switch_changes_the_views_only():
    lib = _contested_library()
    skill = lib.skills["frame"]
    views = {}
    for on in (True, False):
        agent = _agent(AgentConfig(contested_rules=on, fold_claims=True), lib)
        slot = agent._slot_view(skill, 0)
        views[on] = ([lf.get("contested", False) for lf in slot["leaves"]],
                     [lf["leaf_id"] for lf in skill.brief(contested=on)["top_positive_leaves"]])
    assert views[True] == ([True, False, False], ["pos_1"])
    assert views[False] == ([False, False, False], ["pos_1", "pos_0"])
    # the library records contested-rule events only with the switch on
    lib.switches = dataclasses.replace(lib.switches, contest_rules=False)
    assert lib.review_polarity("frame", 1) == []
    lib.switches = dataclasses.replace(lib.switches, contest_rules=True)
    assert [e["event"] for e in lib.review_polarity("frame", 1)] == ["rule_contested"]


def test_contested_rules_off_shows_every_rule_with_its_polarity_in_the_prompt():
    from autorobotist.skills.prompts import render_operation

    lib = _contested_library()
    parent = {"hash": "p", "body": BODY, "fitness": 1.0}
    prompts = {}
    for on in (True, False):
        agent = _agent(AgentConfig(contested_rules=on), lib)
        ctx, _ = agent._propose_context(parent, 1, [lib.skills["frame"]])
        prompts[on] = render_operation("propose", ctx)
    assert "L2 contested rules" in prompts[True]
    assert "L2 contested rules" not in prompts[False] and "tall_legs" in prompts[False]


def test_fold_claims_switch():
    kept = {}
    for on in (True, False):
        lib = _contested_library()
        agent = _agent(AgentConfig(fold_claims=on), lib)
        assert agent.library.switches.fold_claims is on
        events = lib.resolve_contradictions("frame", 1)
        kept[on] = (len(events), sorted(lf.leaf_id for lf in lib.skills["frame"].leaves))
    assert kept[True] == (1, ["pos_0", "pos_1"])
    assert kept[False] == (0, ["neg_2", "pos_0", "pos_1"])


def _duplicated_library() -> SkillLibrary:
    """Two skills of one task, each holding the positive rule ``wide_base`` (a Merge appends both)."""
    lib = SkillLibrary()
    for sid, gains in (("frame", (0.4, 0.2)), ("frame_two", (1.0,))):
        s = lib.add_skill(sid, ["Walker-v0"], "frame", "a rigid frame over actuated legs", 0)
        lf = s.new_leaf("positive", "wide_base", "legs set far apart", 0)
        for i, g in enumerate(gains):
            lf.add_evidence(100 * len(sid) + i, g)
    return lib


def test_fold_duplicates_switch_pools_the_copies_a_merge_leaves():
    out = {}
    for on in (True, False):
        lib = _duplicated_library()
        agent = _agent(AgentConfig(fold_duplicates=on), lib)
        assert agent.library.switches.fold_duplicates is on
        kept = lib.merge(["frame", "frame_two"], "frame", "same archetype", 1).survivor
        rules = [(lf.claim, lf.support, round(lf.avg_gain, 12)) for lf in lib.skills[kept].positive]
        out[on] = rules
    assert out[False] == [("wide_base", 2, 0.3), ("wide_base", 1, 1.0)]  # the paper: every copy stays
    assert out[True] == [("wide_base", 3, round((0.4 + 0.2 + 1.0) / 3, 12))]  # one rule, all the evidence
    lib = _duplicated_library()
    lib.switches = dataclasses.replace(lib.switches, fold_duplicates=True)
    lib.merge(["frame", "frame_two"], "frame", "same archetype", 1)
    event = next(e for e in lib.audit if e["event"] == "duplicates_folded")
    assert event["support"] == 3 and len(event["folded"]) == 2 and len(event["leaf_id_map"]) == 1


def test_import_folds_only_with_the_switch():
    leaves = {}
    for on in (True, False):
        lib = SkillLibrary()
        lib.switches = dataclasses.replace(lib.switches, fold_claims=on)
        lib.import_library(_contested_library(), 0, source={"experiment": "src"})
        leaves[on] = sorted(lf.leaf_id for lf in lib.skills["frame"].leaves)
    assert leaves == {True: ["pos_0", "pos_1"], False: ["neg_2", "pos_0", "pos_1"]}


# ----- state and compatibility --------------------------------------------------------------------------
def test_state_of_a_run_without_the_switches_holds_no_new_keys():
    state = _agent(AgentConfig()).state_dict()
    assert set(state["config"]) == OLD_STATE_KEYS
    paper = _agent(AgentConfig(**{**PROFILE_SWITCHES["paper"], "profile": "paper"}))
    cfg = paper.state_dict()["config"]
    assert set(cfg) == OLD_STATE_KEYS | set(STATE_DEFAULTS) - {"llm_context", "fold_duplicates"}
    plus = _agent(AgentConfig(**{**PROFILE_SWITCHES["auto+"], "profile": "auto+"})).state_dict()["config"]
    assert plus["fold_duplicates"] is True
    assert set(plus) == OLD_STATE_KEYS | {"profile", "fold_duplicates", "history_limit"}
    assert cfg["history_limit"] is None and cfg["profile"] == "paper"
    again = _agent(AgentConfig())
    again.load_state_dict(json.loads(json.dumps(paper.state_dict())))
    assert again.config == paper.config
    assert (again.library.switches.contest_rules, again.library.switches.fold_claims) == (False, False)


def test_an_old_state_loads_with_todays_behaviour():
    state = _agent(AgentConfig()).state_dict()
    assert "profile" not in state["config"]
    agent = _agent(AgentConfig(**{**PROFILE_SWITCHES["paper"], "profile": "paper"}))
    agent.load_state_dict(json.loads(json.dumps(state)))
    assert asdict(agent.config) == asdict(AgentConfig())
    assert (agent.library.switches.contest_rules, agent.library.switches.fold_claims) == (True, True)


# ----- recorded with the run, shown, replayed, resumed ---------------------------------------------------
def _run(tmp_path, name: str, *flags: str, budget: int = 60) -> dict:
    out = tmp_path / name
    assert main(["run", "--task", "Walker-v0", "--method", "auto", *flags, "--budget", str(budget), "--seed", "1",
                 "--protocol", "debug", "--executor", "inline", "--no-cache", "--quiet", "--out", str(out)]) == 0
    return json.loads((out / "config.json").read_text())


def _evals(path):
    with RunStore.open(path, readonly=True) as s:
        return [(r.eval_index, r.body_hash, r.origin, r.fitness) for r in s.evaluations()]


def test_new_runs_record_the_paper_profile_and_replays_follow_the_replayed_run(tmp_path, capsys):
    assert _run(tmp_path, "paper", "--llm", "offline")["options"]["profile"] == "paper"
    assert _run(tmp_path, "plus", "--llm", "offline", "--profile", "auto+")["options"]["profile"] == "auto+"
    with RunStore.open(tmp_path / "paper", readonly=True) as s:
        meta = json.loads(s.meta("prompt_templates"))
        prompts = [r["prompt"] for r in s.llm_records() if r["operation"] == "propose"]
    assert meta["source"] == "paper"
    assert prompts and all(p.startswith("You are an expert soft-robot morphology designer") for p in prompts)
    # a replay takes the replayed run's profile, and reproduces it
    for name in ("paper", "plus"):
        cfg = _run(tmp_path, f"{name}-replay", "--llm", f"replay:{tmp_path / name}")
        assert cfg["options"].get("profile") == ("paper" if name == "paper" else "auto+")
        assert _evals(tmp_path / f"{name}-replay") == _evals(tmp_path / name)
    capsys.readouterr()
    assert main(["show", str(tmp_path / "paper")]) == 0
    assert "agent profile: paper" in capsys.readouterr().out
    assert main(["show", str(tmp_path / "plus")]) == 0
    assert "agent profile: auto+" in capsys.readouterr().out


def test_profile_options_of_a_new_run():
    assert profile_options(None) == {"profile": "paper"}
    assert profile_options("auto+") == {"profile": "auto+"}
    assert profile_options(None, "replay:/nonexistent/run") == {"profile": "paper"}
    with pytest.raises(UnknownOptionError):
        profile_options("best")


def test_a_run_configured_without_a_profile_resumes_as_it_ran(tmp_path, stop_after):
    from autorobotist.evaluation import InlineExecutor
    from autorobotist.run.runner import resume_run, start_run

    p = make_protocol("debug")
    cfg = RunConfig("Walker-v0", 5, "auto", 90, "debug", p.params(), 4, options={"llm": "offline"})
    start_run(cfg, tmp_path / "full", executor=InlineExecutor(), progress=False)
    with pytest.raises(KeyboardInterrupt):
        start_run(cfg, tmp_path / "cut", executor=InlineExecutor(), progress=False, observers=[stop_after(37)])
    resume_run(tmp_path / "cut", executor=InlineExecutor(), progress=False)
    assert _evals(tmp_path / "cut") == _evals(tmp_path / "full")
    plus = cfg.with_(options={"llm": "offline", "profile": "auto+"})
    start_run(plus, tmp_path / "plus", executor=InlineExecutor(), progress=False)
    assert _evals(tmp_path / "plus") == _evals(tmp_path / "full")
    assert (json.loads((tmp_path / "plus" / "library.json").read_text())
            == json.loads((tmp_path / "full" / "library.json").read_text()))



def test_a_paper_run_resumes_exactly(tmp_path, stop_after):
    from autorobotist.evaluation import InlineExecutor
    from autorobotist.run.runner import resume_run, start_run

    p = make_protocol("debug")
    cfg = RunConfig("Walker-v0", 5, "auto", 90, "debug", p.params(), 4, options={"llm": "offline", "profile": "paper"})
    start_run(cfg, tmp_path / "full", executor=InlineExecutor(), progress=False)
    with pytest.raises(KeyboardInterrupt):
        start_run(cfg, tmp_path / "cut", executor=InlineExecutor(), progress=False, observers=[stop_after(37)])
    resume_run(tmp_path / "cut", executor=InlineExecutor(), progress=False)
    assert _evals(tmp_path / "cut") == _evals(tmp_path / "full")
    with RunStore.open(tmp_path / "cut", readonly=True) as s:
        state = s.last_generation()["searcher_state"]
    assert state["config"]["profile"] == "paper" and state["config"]["history_limit"] is None
    assert state["config"]["fold_claims"] is False and state["config"]["prompt_set"] == "paper"
