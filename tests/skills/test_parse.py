"""LLM answer parsing: JSON extraction, per-operation parsers, body vetting."""

from __future__ import annotations

import json

import pytest

from autorobotist.design.body import Body
from autorobotist.skills.parse import (
    ParseError,
    extract_json,
    parse_add,
    parse_attribute,
    parse_body,
    parse_diagnose,
    parse_merge,
    parse_propose,
    parse_propose_init,
    vet_body,
    vet_proposals,
)

PARENT = [[1, 1, 1, 1, 1], [1, 3, 3, 3, 1], [1, 0, 0, 0, 1], [1, 0, 0, 0, 1], [4, 0, 0, 0, 4]]
CHILD = [[1, 1, 1, 1, 1], [1, 3, 3, 3, 1], [1, 0, 0, 0, 1], [4, 0, 0, 0, 4], [4, 0, 0, 0, 4]]
CHILD2 = [[1, 1, 1, 1, 1], [1, 3, 4, 3, 1], [1, 0, 0, 0, 1], [4, 0, 0, 0, 4], [4, 0, 0, 0, 4]]
COND = "a rigid horizontal beam carried by two or more actuated legs that push against the ground"
KNOWN = {"beam_walker": {"pos_0", "neg_1"}, "shell_roller": set()}


def design(slot, body, skill="beam_walker", leaf="pos_0"):
    return {
        "slot_index": slot,
        "body": body,
        "reasoning": "r",
        "based_on_skill": skill,
        "intended_leaf_id": leaf,
    }


def answer(**kw) -> str:
    return json.dumps(kw)


# ----- extraction -----------------------------------------------------------------------------
def test_extract_plain_fenced_and_prose() -> None:
    obj = {"designs": [{"body": PARENT}]}
    assert extract_json(json.dumps(obj)) == obj
    assert extract_json("```json\n" + json.dumps(obj) + "\n```") == obj
    assert extract_json("Sure! Here you go:\n```\n" + json.dumps(obj) + "\n```\nCheers") == obj
    assert extract_json("I think {this} is it. " + json.dumps(obj) + " Hope that helps {x}.") == obj
    assert extract_json('Answer: {"a": "brace } in a string", "b": [1, 2,],}') == {
        "a": "brace } in a string",
        "b": [1, 2],
    }
    # the first balanced top-level object wins
    assert extract_json('{"first": 1} and {"second": 2}') == {"first": 1}


@pytest.mark.parametrize("text", ["", "   \n ", None])
def test_extract_empty_response(text) -> None:
    with pytest.raises(ParseError, match="empty"):
        extract_json(text)


@pytest.mark.parametrize("text", ["no json here", '{"unterminated": [1, 2', "[1, 2, 3]", "{not: valid}"])
def test_extract_malformed(text: str) -> None:
    with pytest.raises(ParseError, match="no JSON object"):
        extract_json(text)


# ----- propose --------------------------------------------------------------------------------
def test_parse_propose_happy_path() -> None:
    text = (
        "Here:\n```json\n"
        + answer(designs=[design(0, CHILD), design(1, CHILD2, "shell_roller", None)])
        + "\n```"
    )
    res = parse_propose(text, 2, 5, KNOWN)
    assert res.failed_slots == [] and res.rejected == []
    d0, d1 = res.designs
    assert (
        d0.body == Body.from_list(CHILD)
        and d0.based_on_skill == "beam_walker"
        and d0.intended_leaf_id == "pos_0"
    )
    assert d1.based_on_skill == "shell_roller" and d1.intended_leaf_id is None


def test_parse_propose_wrong_number_and_duplicates() -> None:
    text = answer(designs=[design(0, CHILD), design(0, CHILD2), design(5, CHILD)])
    res = parse_propose(text, 3, 5, KNOWN)
    assert [s.slot_index for s in res.designs] == [0]
    assert res.failed_slots == [1, 2]
    assert any("duplicate slot_index 0" in r for r in res.rejected)
    assert any("slot_index 5" in r for r in res.rejected)
    assert any("slot 1: no design returned" in r for r in res.rejected)


def test_parse_propose_positional_fallback() -> None:
    items = [{"body": CHILD, "based_on_skill": "beam_walker"}, {"body": CHILD2}]
    res = parse_propose(answer(designs=items), 2, 5, KNOWN, slot_skills={0: "beam_walker", 1: "shell_roller"})
    assert [d.slot_index for d in res.designs] == [0, 1]
    assert res.designs[1].based_on_skill == "shell_roller"
    assert any("by position" in n for n in res.notes)


def test_parse_propose_wrong_shapes() -> None:
    items = [
        design(0, [[1, 3], [3, 1]]),
        design(1, [1, 3, 3, 1]),
        design(2, [[1, 3, 3, 1, 1], [1, 1]]),
        design(3, [["a", 1, 1, 1, 1]] * 5),
        design(4, "not a body"),
    ]
    res = parse_propose(answer(designs=items), 5, 5, KNOWN)
    assert res.designs == []
    assert "wrong shape 2x2" in res.slots[0].reason
    assert "list of lists" in res.slots[1].reason
    assert "different lengths" in res.slots[2].reason
    assert "integers" in res.slots[3].reason
    assert res.slots[4].reason


def test_parse_propose_unknown_skill_and_leaf() -> None:
    items = [design(0, CHILD, "ghost_skill"), design(1, CHILD2, "beam_walker", "rigid_side_frame")]
    res = parse_propose(answer(designs=items), 2, 5, KNOWN)
    # an unknown skill keeps the body as an untargeted edit (issue 12, item 6)
    ghost = res.slots[0].design
    assert res.failed_slots == [] and ghost is not None and ghost.based_on_skill is None
    assert any("'ghost_skill' names no skill" in n for n in ghost.notes)
    d = res.slots[1].design
    assert d is not None and d.intended_leaf_id is None
    assert any("rigid_side_frame" in n for n in d.notes)


def test_parse_propose_unusable_document() -> None:
    with pytest.raises(ParseError, match="designs"):
        parse_propose(answer(results=[]), 2, 5, KNOWN)
    with pytest.raises(ParseError, match="list"):
        parse_propose(answer(designs="lots"), 2, 5, KNOWN)
    res = parse_propose(answer(designs=[]), 2, 5, KNOWN)
    assert res.failed_slots == [0, 1]


def test_parse_propose_init() -> None:
    items = [{"body": CHILD, "reasoning": "a"}, {"body": [[1]]}, {"body": CHILD2}, {"body": PARENT}, 7]
    res = parse_propose_init(answer(designs=items), 3, 5)
    assert [d.slot_index for d in res.designs] == [0, 2]
    assert res.failed_slots == [1]
    assert any("more designs" in r for r in res.rejected)
    assert any("not a JSON object" in r for r in res.rejected)
    short = parse_propose_init(answer(designs=[{"body": CHILD}]), 3, 5)
    assert short.failed_slots == [1, 2]


# ----- vetting --------------------------------------------------------------------------------
def test_vet_body_repairs_local_problems() -> None:
    fixed_voxel = [row[:] for row in CHILD]
    fixed_voxel[0][0] = 5  # FIXED next to rigid voxels -> soft
    body, reason, actions = vet_body(Body.from_list(fixed_voxel), 5)
    assert body is not None and reason == "" and actions
    assert int(body.grid[0, 0]) == 2
    out_of_range = [row[:] for row in CHILD]
    out_of_range[1][2] = 9
    body, _, actions = vet_body(Body.from_list(out_of_range), 5)
    assert body is not None and any("illegal value 9" in a for a in actions)
    stray = [row[:] for row in CHILD]
    stray[3][2] = 2  # one detached voxel
    body, _, actions = vet_body(Body.from_list(stray), 5)
    assert body is not None and int(body.grid[3, 2]) == 0 and any("stray" in a for a in actions)


def test_vet_body_refuses_a_fixed_heavy_body() -> None:
    """Issue 17: a body with 10 FIXED cells is refused (not "repaired" into 10 soft cells and credited)."""
    heavy = [row[:] for row in CHILD]
    for r, c in [(0, 0), (0, 1), (0, 2), (0, 3), (0, 4), (1, 0), (1, 4), (2, 0), (2, 4), (3, 0)]:
        heavy[r][c] = 5
    body, reason, _ = vet_body(Body.from_list(heavy), 5)
    assert body is None and "not repairable" in reason and "10 cells hold FIXED" in reason


def test_vet_body_rejects_unrepairable_and_duplicates() -> None:
    split = [[1, 1, 0, 3, 3], [1, 1, 0, 3, 3], [0, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 0, 0]]
    body, reason, _ = vet_body(Body.from_list(split), 5)
    assert body is None and "disconnected" in reason and "not repairable" in reason
    no_act = [[1, 1, 1, 0, 0], [2, 2, 2, 0, 0]] + [[0] * 5] * 3
    body, reason, _ = vet_body(Body.from_list(no_act), 5)
    assert body is None and "actuator" in reason
    fixed_no_act = [[1, 1, 5, 0, 0], [2, 2, 2, 0, 0]] + [[0] * 5] * 3
    body, reason, actions = vet_body(Body.from_list(fixed_no_act), 5)
    assert body is None and "fixed_voxel" in reason and "ambiguous" in reason
    assert actions == ["illegal value 5 -> soft"]
    body, reason, _ = vet_body(Body.from_list([[1, 3], [3, 1]]), 5)
    assert body is None and "wrong_shape" in reason
    parent = Body.from_list(PARENT)
    body, reason, _ = vet_body(parent, 5, parent_hash=parent.hash)
    assert body is None and "parent" in reason
    child = Body.from_list(CHILD)
    body, reason, _ = vet_body(child, 5, seen_hashes={child.hash}, parent_hash=parent.hash)
    assert body is None and "duplicate" in reason
    assert vet_body(child, 5, seen_hashes={parent.hash})[0] == child


def test_vet_proposals_catches_batch_duplicates_and_keeps_repairs() -> None:
    fixed_voxel = [row[:] for row in CHILD2]
    fixed_voxel[0][0] = 5
    items = [design(0, CHILD), design(1, CHILD), design(2, PARENT), design(3, fixed_voxel)]
    parsed = parse_propose(answer(designs=items), 4, 5, KNOWN)
    vetted = vet_proposals(parsed, 5, seen_hashes=(), parent_hash=Body.from_list(PARENT).hash)
    assert [d.slot_index for d in vetted.designs] == [0, 3]
    assert "duplicate" in vetted.slots[1].reason and "parent" in vetted.slots[2].reason
    assert any("repair" in n for n in vetted.designs[1].notes)
    assert len(parsed.designs) == 4  # the input result is not modified


# ----- attribute ------------------------------------------------------------------------------
def test_parse_attribute() -> None:
    items = [
        {"local_index": 0, "skill_id": "beam_walker", "reason": "beam on legs"},
        {"local_index": 1, "skill_id": None, "reason": "nothing fits"},
        {"local_index": 2, "skill_id": "ghost"},
        {"local_index": 0, "skill_id": "shell_roller"},
        {"local_index": 9, "skill_id": "beam_walker"},
        {"local_index": "3", "skill_id": "null"},
    ]
    res = parse_attribute(answer(assignments=items), 5, KNOWN)
    assert res.skill_for(0) == "beam_walker" and res.skill_for(1) is None and res.skill_for(3) is None
    assert res.missing == [2, 4]
    assert len(res.rejected) == 3
    assert any("unknown skill id 'ghost'" in r for r in res.rejected)
    with pytest.raises(ParseError):
        parse_attribute("nothing", 2, KNOWN)


# ----- add ------------------------------------------------------------------------------------
def add_answer(**over) -> str:
    skill = {
        "skill_id": "legged_beam",
        "task_family": ["Walker-v0"],
        "condition": COND,
        "l1": {"structure": "beam", "condition": COND},
        "l2": {"positive": [], "negative": [], "next_leaf_id_counter": 0},
        "l3": {"observations": [], "next_obs_id_counter": 0},
    }
    patch = over.pop("skill", {})
    skill = None if patch is None else {**skill, **patch}
    decision = {
        "action": "add",
        "inspired_obs_ids": [3, 4],
        "skill": skill,
        "reasoning": {"duplicate_risk": "low", "nearest_existing_skill": None, "why_add_or_no_add": "clear"},
    }
    decision.update(over)
    return "```json\n" + json.dumps({"decision": decision}) + "\n```"


def test_parse_add_accepts_a_good_skill() -> None:
    res = parse_add(add_answer(), ["beam_walker"], {3: 0.5, 4: 1.2, 5: -0.1}, task="Walker-v0")
    assert res.accepted and res.skill is not None
    assert (
        res.skill.skill_id == "legged_beam" and res.skill.structure == "beam" and res.skill.condition == COND
    )
    assert res.inspired_obs_ids == [3, 4] and res.skill.task_family == ["Walker-v0"]


@pytest.mark.parametrize(
    ("over", "why"),
    [
        ({"skill": {"skill_id": "legged_beam_v2"}}, "version"),
        ({"skill": {"skill_id": "beam_walker"}}, "already exists"),
        ({"skill": {"skill_id": "a_very_long_name"}}, "words"),
        ({"skill": {"l1": {"structure": "beam", "condition": COND + " at (1,2)"}}}, "coordinates"),
        ({"skill": {"l1": {"structure": "side beam frame", "condition": COND}}}, "one lower-case word"),
        ({"skill": {"l2": {"positive": [{"claim": "x"}], "negative": []}}}, "L2"),
        ({"skill": {"l3": {"observations": [1]}}}, "L3"),
        (
            {"reasoning": {"duplicate_risk": "high", "nearest_existing_skill": "beam_walker"}},
            "duplicate_risk",
        ),
        ({"inspired_obs_ids": [5, 99]}, "no inspired_obs_ids"),
        ({"action": "maybe"}, "neither"),
        ({"skill": None}, "not an object"),
    ],
)
def test_parse_add_refusals(over, why) -> None:
    res = parse_add(add_answer(**over), ["beam_walker"], {3: 0.5, 4: 1.2, 5: -0.1}, task="Walker-v0")
    assert not res.accepted and res.action == "no_add" and res.skill is None
    assert any(why in r for r in res.rejected), res.rejected


def test_parse_add_no_add_and_partial_inspired() -> None:
    res = parse_add(add_answer(action="no_add", skill=None, inspired_obs_ids=[]), [], [3])
    assert res.action == res.requested_action == "no_add" and res.rejected == []
    res = parse_add(add_answer(inspired_obs_ids=[3, 77]), [], [3, 4])
    assert res.accepted and res.inspired_obs_ids == [3]
    assert any("77" in r for r in res.rejected)
    with pytest.raises(ParseError, match="decision"):
        parse_add('{"answer": 1}', [], [3])


# ----- diagnose -------------------------------------------------------------------------------
def test_parse_diagnose_decisions() -> None:
    doc = {
        "leaf_assignments": [
            {
                "obs_id": 1,
                "decision": "match_existing",
                "leaf_id": "pos_0",
                "description_update": {"mode": "append", "text": "with soft feet"},
            },
            {
                "obs_id": 2,
                "decision": "new_leaf",
                "polarity": "positive",
                "claim": "Twin Legs",
                "description": "two actuated legs under the beam",
            },
            {"obs_id": 3, "decision": "no_leaf"},
            {
                "obs_id": 4,
                "decision": "new_leaf",
                "polarity": "negative",
                "claim": "row_0_empty",
                "description": "empty top",
            },
            {
                "obs_id": 5,
                "decision": "new_leaf",
                "polarity": "negative",
                "claim": "hollow_core",
                "description": "the voxel at (2,2) is empty",
            },
            {"obs_id": 6, "decision": "match_existing", "leaf_id": "pos_7"},
            {"obs_id": 42, "decision": "no_leaf"},
            {"obs_id": 3, "decision": "no_leaf"},
            {
                "obs_id": 7,
                "decision": "match_existing",
                "leaf_id": "neg_1",
                "description_update": {"mode": "overwrite", "text": "column 4 collapses"},
            },
            {"obs_id": 8, "decision": "guess"},
        ],
        "standalone_new_leaves": [
            {
                "polarity": "positive",
                "claim": "wide_stance",
                "description": "legs at both outer edges",
                "supporting_obs_ids": [1, 10],
            },
            {
                "polarity": "positive",
                "claim": "lone_case",
                "description": "one case",
                "supporting_obs_ids": [1, 1],
            },
            {
                "polarity": "negative",
                "claim": "thin_neck",
                "description": "a one-voxel link",
                "supporting_obs_ids": [2, 99],
            },
        ],
    }
    res = parse_diagnose(
        json.dumps(doc), obs_ids=range(1, 9), leaf_ids={"pos_0", "neg_1"}, context_obs_ids=[10]
    )
    by = {a.obs_id: a for a in res.assignments}
    assert set(by) == {1, 2, 3, 7}
    assert by[1].description_update.mode == "append"
    assert by[2].claim == "twin_legs" and by[2].polarity == "positive"
    assert by[7].leaf_id == "neg_1" and by[7].description_update is None  # update dropped, match kept
    assert [s.claim for s in res.standalone] == ["wide_stance"]
    assert res.unresolved == [4, 5, 6, 8]
    text = " | ".join(res.rejected)
    for needle in (
        "row/column",
        "coordinates",
        "pos_7",
        "42",
        "second decision",
        "description_update dropped",
        "guess",
        "at least 2",
    ):
        assert needle in text, needle


def test_parse_diagnose_gain_signs_and_errors() -> None:
    doc = {
        "leaf_assignments": [
            {
                "obs_id": 1,
                "decision": "new_leaf",
                "polarity": "negative",
                "claim": "tall_tower",
                "description": "tall",
            },
            {
                "obs_id": 2,
                "decision": "new_leaf",
                "polarity": "positive",
                "claim": "low_body",
                "description": "low",
            },
        ]
    }
    res = parse_diagnose(json.dumps(doc), [1, 2], [], gains={1: 0.4, 2: None})
    assert [a.obs_id for a in res.assignments] == [2]
    assert "gain < 0" in res.rejected[0]
    with pytest.raises(ParseError):
        parse_diagnose('{"something": []}', [1], [])
    assert parse_diagnose('{"leaf_assignments": []}', [1], []).unresolved == [1]


def test_standalone_leaf_support_must_have_the_gain_sign_of_its_polarity() -> None:
    """Issue 17: a standalone positive leaf supported by observations with negative gains is not created."""
    leaf = {"polarity": "positive", "claim": "wide_feet", "description": "Feet spread over the whole base.",
            "supporting_obs_ids": [1, 2, 3]}
    doc = json.dumps({"leaf_assignments": [], "standalone_new_leaves": [leaf]})
    res = parse_diagnose(doc, [1, 2, 3], [], gains={1: 0.5, 2: -0.2, 3: -0.4})
    assert res.standalone == [] and "got 1" in res.rejected[0]
    assert any("obs 2 dropped" in n and "gain > 0" in n for n in res.notes)
    res = parse_diagnose(doc, [1, 2, 3], [], gains={1: 0.5, 2: 0.2, 3: -0.4})
    assert [st.supporting_obs_ids for st in res.standalone] == [[1, 2]]


def test_an_echoed_schema_example_before_the_answer_is_skipped() -> None:
    """Issue 17: a model that repeats the prompt's JSON example (here with a concrete body) and then answers."""
    echo = design(0, [[0] * 5] * 5, "the slot's skill_id, or null", "a leaf_id such as pos_0, or null")
    text = ("You asked for this form:\n" + answer(designs=[echo]) + "\nMy answer:\n"
            + answer(designs=[design(0, CHILD, "beam_walker", "pos_0")]))
    res = parse_propose(text, 1, 5, KNOWN, {0: "beam_walker"})
    assert res.designs and res.designs[0].body.to_list() == CHILD and res.designs[0].intended_leaf_id == "pos_0"
    assert any("read the last one as the answer" in n for n in res.notes)


# ----- merge ----------------------------------------------------------------------------------
def test_parse_merge() -> None:
    doc = {
        "clusters": [
            {"group_label": "legged beam", "skill_ids": ["a", "b"], "reason": "same"},
            {"group_label": "x", "skill_ids": ["b", "c"]},
            {"group_label": "solo", "skill_ids": ["c", "c"]},
            {"group_label": "ghost", "skill_ids": ["c", "zzz"]},
            {"group_label": "much_too_long_label", "skill_ids": ["c", "d"]},
            {"group_label": "cd_pair", "skill_ids": ["c", "d"]},
        ]
    }
    res = parse_merge(json.dumps(doc), ["a", "b", "c", "d"])
    assert [(c.group_label, c.skill_ids) for c in res.clusters] == [
        ("legged_beam", ["a", "b"]),
        ("cd_pair", ["c", "d"]),
    ]
    text = " | ".join(res.rejected)
    assert "earlier cluster" in text and "at least 2" in text and "zzz" in text and "4 words" in text
    assert parse_merge('{"clusters": []}', ["a"]).clusters == []
    assert parse_merge("[]", ["a"]).clusters == []  # a bare list is read as the clusters list
    with pytest.raises(ParseError):
        parse_merge("no answer", ["a"])


def test_parse_body_text_grid() -> None:
    body, reason = parse_body("1 1 1\n3 0 3\n3 0 3", 3)
    assert body is not None and reason == ""
    body, reason = parse_body([[1.0, 3.0], [3.0, 1.0]], 2)
    assert body is not None
    body, reason = parse_body([[True, 1], [1, 3]], 2)
    assert body is None
