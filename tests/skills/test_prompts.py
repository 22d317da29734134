"""Prompt templates and the context → prompt builders."""

from __future__ import annotations

import pytest

from autorobotist.design.body import Body
from autorobotist.skills.library import SkillLibrary
from autorobotist.skills.prompts import (
    RENDERERS,
    TEMPLATE_NAMES,
    PromptContextError,
    TemplateError,
    format_body,
    load_template,
    render,
    render_add,
    render_attribute,
    render_diagnose,
    render_merge,
    render_operation,
    render_propose,
    render_propose_init,
    template_fields,
    unrendered_placeholders,
)

PARENT = [[1, 1, 1, 1, 1], [1, 3, 3, 3, 1], [1, 0, 0, 0, 1], [1, 0, 0, 0, 1], [4, 0, 0, 0, 4]]
CHILD = [[1, 1, 1, 1, 1], [1, 3, 3, 3, 1], [1, 0, 0, 0, 1], [4, 0, 0, 0, 4], [4, 0, 0, 0, 4]]
COND = "a rigid horizontal beam carried by two or more actuated legs that push against the ground"
L1 = {"structure": "beam", "condition": COND}
POS = {
    "leaf_id": "pos_0",
    "polarity": "positive",
    "claim": "rigid_side_frame",
    "description": "a rigid frame hugs the actuator band",
    "avg_gain": 0.41,
    "support": 3,
}
NEG = {
    "leaf_id": "neg_1",
    "polarity": "negative",
    "claim": "hollow_core",
    "description": "an empty centre lets the body fold",
    "avg_gain": -0.8,
    "support": 2,
}
OBS = {"obs_id": 7, "body": CHILD, "parent_body": PARENT, "fitness": 1.5, "gain": 0.25}


def propose_ctx(**over):
    ctx = {
        "task": "Walker-v0",
        "task_desc": "Walk as far as possible to the right on flat ground.",
        "grid_size": 5,
        "n_designs": 2,
        "mutation_range": [1, 3],
        "parent_body": PARENT,
        "parent_fitness": 1.25,
        "slots": [
            {"slot_index": 0, "skill_id": "beam_walker", "l1": L1, "leaves": [POS, NEG]},
            {"slot_index": 1, "skill_id": None, "l1": None, "leaves": []},
        ],
        "history": [{"child_body": CHILD, "child_fitness": 0.9, "voxel_diff": [[3, 0, 1, 4], [3, 4, 1, 4]]}],
        "reference_bodies": [],
        "transfer": None,
    }
    ctx.update(over)
    return ctx


CONTEXTS = {
    "propose_init": {"task": "Walker-v0", "task_desc": "Walk right.", "grid_size": 5, "n_designs": 4},
    "propose": propose_ctx(),
    "attribute": {
        "skills": [{"skill_id": "beam_walker", "l1": L1, "top_positive_leaves": [POS]}],
        "designs": [{"local_index": 0, "body": CHILD}, {"local_index": 1, "body": PARENT}],
    },
    "add": {
        "task": "Walker-v0",
        "high": [OBS],
        "low": [{**OBS, "obs_id": 8, "fitness": 0.1, "gain": -1.0}],
        "existing": [{"skill_id": "beam_walker", "l1": L1, "top_positive_leaves": [POS]}],
    },
    "diagnose": {
        "skill_id": "beam_walker",
        "l1_condition": COND,
        "leaves": [POS, NEG],
        "unassigned": [OBS, {**OBS, "obs_id": 9, "parent_body": None, "gain": None}],
        "context_obs": [{**OBS, "obs_id": 3}],
        "gen_mean": 1.1,
        "gen_p25": 0.7,
    },
    "merge": {
        "skills": [
            {"skill_id": "beam_walker", "task_family": ["Walker-v0"], "l1": L1},
            {"skill_id": "leg_beam", "task_family": ["Walker-v0"], "l1": L1},
        ]
    },
}


def test_every_template_ships_with_the_package() -> None:
    for name in TEMPLATE_NAMES:
        assert load_template(name).strip(), name
    with pytest.raises(TemplateError, match="unknown"):
        load_template("nope")


def test_render_fails_loudly_on_missing_fields() -> None:
    with pytest.raises(TemplateError, match="grid_size"):
        render("body_requirements")
    assert template_fields("transfer_cross_grid") == {
        "current_env",
        "current_grid",
        "source_grid",
        "source_exp",
    }
    # substituted values are not rendered again
    text = render("reference_cross_grid", source_grid="{sneaky}")
    assert "{sneaky}" in text


@pytest.mark.parametrize("op", sorted(RENDERERS))
def test_every_operation_renders_fully(op: str) -> None:
    text = render_operation(op, CONTEXTS[op])
    assert unrendered_placeholders(text) == []
    assert "\n\n\n" not in text and text.endswith("\n")


def test_every_template_is_reachable_with_sample_contexts() -> None:
    texts = [render_operation(op, ctx) for op, ctx in CONTEXTS.items()]
    refs = [{"body": PARENT, "fitness": 3.0}]
    texts.append(
        render_propose(
            propose_ctx(
                transfer={"mode": "same_grid", "source_grid": 5, "source_exp": "w5"}, reference_bodies=refs
            )
        )
    )
    big = [[0] * 10 for _ in range(10)]
    texts.append(
        render_propose(
            propose_ctx(
                grid_size=10,
                parent_body=big,
                mutation_range=[1, 10],
                transfer={"mode": "cross_grid", "source_grid": 5, "source_exp": "w5"},
                reference_bodies=refs,
            )
        )
    )
    joined = "\n".join(texts)
    for name in TEMPLATE_NAMES:
        first_line = load_template(name).strip().splitlines()[0]
        if not template_fields(name) or "{" not in first_line:
            assert first_line in joined, name


def test_propose_init_prompt_content() -> None:
    text = render_propose_init(CONTEXTS["propose_init"])
    assert "exactly 4 robot bodies" in text and "<5x5 matrix of integers>" in text
    assert "0 = EMPTY" in text and "5 x 5 matrix" in text and "Walk right." in text


def test_propose_prompt_content() -> None:
    text = render_propose(CONTEXTS["propose"])
    assert format_body(PARENT) in text and "fitness = 1.250" in text
    assert "leaf_id=pos_0" in text and "leaf_id=neg_1" in text and "rigid_side_frame" in text
    assert "child_fitness=0.900" in text and "(3,0) 1->4; (3,4) 1->4" in text and format_body(CHILD) in text
    assert "between 1 and 3 voxels" in text and "5 x 5" in text
    assert "Slot 1: no skill assigned" in text
    assert "Transfer context" not in text and "Reference designs" not in text


def test_no_l2l3_removes_rules_and_history() -> None:
    full = render_propose(CONTEXTS["propose"])
    ablated = render_propose(CONTEXTS["propose"], no_l2l3=True)
    assert COND in ablated
    for gone in (
        "leaf_id=pos_0",
        "rigid_side_frame",
        "hollow_core",
        POS["description"],
        "child_fitness=0.900",
        format_body(CHILD),
        "L2 positive rules:",
    ):
        assert gone in full and gone not in ablated, gone
    assert render_operation("propose", CONTEXTS["propose"], no_l2l3=True) == ablated


def test_a4_prompt_does_not_ask_for_rules_or_history() -> None:
    """Issue 17: the A4 propose prompt shows no rules and no history, so its text does not tell the model to
    use L2 rules and history or to name an intended_leaf_id; the full prompt keeps those instructions."""
    full = render_propose(CONTEXTS["propose"])
    ablated = render_propose(CONTEXTS["propose"], no_l2l3=True)
    for gone in ("The concrete edits come from the L2 rules and the parent's history",
                 "the L2 rule it tries to realise", '"a leaf_id such as pos_0, or null"',
                 "the L2 rules and the parent's history decide which cells change", "Every history entry"):
        assert gone in full and gone not in ablated, gone
    assert "Give null as `intended_leaf_id`" in ablated and '"intended_leaf_id": null' in ablated
    # no constraint refers to a history the prompt does not show
    assert [ln for ln in ablated.splitlines() if "history" in ln.lower() and "no history" not in ln.lower()] == []
    assert "- Every design must differ structurally from the parent and from the other designs." in ablated


def test_an_own_template_lacking_what_the_run_fills_is_warned_about(tmp_path) -> None:
    """Issue 17: the paper's Appendix A propose_init has no transfer-context or library block; a transfer run
    with it warns instead of silently losing the transfer context."""
    from autorobotist.skills.prompts import TemplateSet, lost_context

    (tmp_path / "propose_init.txt").write_text("Create {n_designs} robots for {task}.\n")
    own = TemplateSet.from_dir(tmp_path)
    msgs = lost_context(own, transfer=True, reference=True)
    assert len(msgs) == 3 and all("propose_init.txt" in m for m in msgs)
    assert any("{transfer_context_block}" in m for m in msgs) and any("{library_block}" in m for m in msgs)
    assert lost_context(own, transfer=False, reference=False) == []
    assert lost_context(TemplateSet.package(), transfer=True, reference=True) == []


def test_transfer_and_reference_blocks() -> None:
    refs = [{"body": PARENT, "fitness": 3.0}]
    same = render_propose(
        propose_ctx(
            transfer={"mode": "same_grid", "source_grid": 5, "source_exp": "w5"}, reference_bodies=refs
        )
    )
    assert "Transfer context" in same and '"w5"' in same and "this very task" in same
    assert "Reference 1 (fitness = 3.000)" in same and "practice" in same
    big = Body.from_list([[0] * 9 + [3]] + [[0] * 10] * 9)
    cross = render_propose(
        propose_ctx(
            grid_size=10,
            parent_body=big,
            n_designs=1,
            slots=[CONTEXTS["propose"]["slots"][0]],
            history=[],
            transfer={"mode": "cross_grid", "source_grid": 5, "source_exp": "w5"},
            reference_bodies=refs,
        )
    )
    assert "10x10 voxel grid" in cross and "5x5" in cross and "do NOT copy" in cross
    assert "(no earlier edits of this parent)" in cross
    with pytest.raises(PromptContextError, match="transfer mode"):
        render_propose(propose_ctx(transfer={"mode": "sideways"}))


def test_other_builders() -> None:
    att = render_attribute(CONTEXTS["attribute"])
    assert "skill_id=beam_walker" in att and "Design local_index=1:" in att and format_body(PARENT) in att
    add = render_add(CONTEXTS["add"])
    assert "obs_id=7 fitness=1.500 gain=+0.250" in add and '"task_family": ["Walker-v0"]' in add
    assert "only 1 skill(s)" in add
    assert "no skill for this task yet" in render_add({**CONTEXTS["add"], "existing": []})
    assert "Cold-start note" not in render_add(CONTEXTS["add"])
    diag = render_diagnose(CONTEXTS["diagnose"])
    assert "gen_mean = 1.100" in diag and "p25 = 0.700" in diag and '"leaf_id": "pos_0"' in diag
    assert "Cold-start note" in diag and '"obs_id": 3' in diag
    no_cold = {**CONTEXTS["diagnose"], "unassigned": [OBS]}
    assert "Cold-start note" not in render_diagnose(no_cold)
    merge = render_merge(CONTEXTS["merge"])
    assert "skill_id=leg_beam" in merge and "task_family: Walker-v0" in merge
    with pytest.raises(PromptContextError, match="skills"):
        render_merge({})
    with pytest.raises(TemplateError):
        render_operation("dance", {})


def test_contexts_from_library_views_render() -> None:
    lib = SkillLibrary()
    s = lib.add_skill("beam_walker", ["Walker-v0"], "beam", COND, gen=0)
    s.new_leaf("positive", "rigid_side_frame", "a rigid frame hugs the actuator band", 0)
    o = lib.new_observation(CHILD, "Walker-v0", 5, 1.5, parent_body=PARENT, parent_fitness=1.25)
    lib.attribute(o, "beam_walker")
    text = render_propose(propose_ctx(slots=[s.slot_view(0)], n_designs=1))
    assert "leaf_id=pos_0" in text
    assert "skill_id=beam_walker" in render_attribute({"skills": [s.brief()], "designs": []})
    assert "skill_id=beam_walker" in render_merge({"skills": [s.family_view()]})
    diag = render_diagnose(
        {
            "skill_id": s.skill_id,
            "l1_condition": s.l1.condition,
            "leaves": [lf.view() for lf in s.leaves],
            "unassigned": [x.view() for x in s.pending_observations()],
            "context_obs": [],
            "gen_mean": 1.0,
            "gen_p25": None,
        }
    )
    assert "p25 = n/a" in diag and unrendered_placeholders(diag) == []


# ----- template sets (--prompts DIR, issue 12) -------------------------------------------------------
def test_package_templates_pass_the_placeholder_checks() -> None:
    from autorobotist.skills.prompts import TEMPLATE_FIELDS, TemplateSet

    ts = TemplateSet.package()
    assert set(ts.hashes()) == set(TEMPLATE_NAMES) == set(TEMPLATE_FIELDS)
    assert ts.describe()["source"] == "package" and ts.overridden == []


def test_own_template_folder_is_checked_at_load(tmp_path) -> None:
    from autorobotist.skills.prompts import TemplateSet

    (tmp_path / "merge.txt").write_text("Duplicates among:\n{skills_full_content}\n")
    ts = TemplateSet.from_dir(tmp_path)
    assert ts.overridden == ["merge"] and ts.text("merge").startswith("Duplicates")
    assert ts.hashes()["merge"] != TemplateSet.package().hashes()["merge"]
    (tmp_path / "merge.txt").write_text("Duplicates among: {skills} in {task_family}\n")
    with pytest.raises(TemplateError) as e:
        TemplateSet.from_dir(tmp_path)
    msg = str(e.value)
    assert "merge.txt" in msg and "unknown field(s) ['skills', 'task_family']" in msg
    assert "missing required field(s) ['skills_full_content']" in msg
    (tmp_path / "merge.txt").unlink()
    (tmp_path / "propse.txt").write_text("typo in the file name\n")
    with pytest.raises(TemplateError, match="unknown template file"):
        TemplateSet.from_dir(tmp_path)
    with pytest.raises(TemplateError, match="not a folder"):
        TemplateSet.from_dir(tmp_path / "nope")


def test_paper_style_placeholders_render() -> None:
    """The paper's Appendix A writes {parent_fitness:.3f} and <BODY_REQUIREMENTS>; both work."""
    from autorobotist.skills.prompts import TemplateSet, load_template

    paper = ("Parent (fitness={parent_fitness:.3f}):\n{parent_body}\n{skill_assignments_block}\n"
             "Return {n_designs} designs.\nRequirements:\n<BODY_REQUIREMENTS>\n")
    texts = {n: load_template(n) for n in TEMPLATE_NAMES}
    texts["propose"] = paper
    out = render_propose(propose_ctx(), templates=TemplateSet(texts, "paper"))
    assert "Parent (fitness=1.250):" in out
    assert "<BODY_REQUIREMENTS>" not in out and not unrendered_placeholders(out)
    assert load_template("body_requirements").splitlines()[0].split("{")[0] in out
