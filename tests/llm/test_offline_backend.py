"""The offline heuristic backend: deterministic, schema-exact, valid and coordinate-free answers."""

from __future__ import annotations

import json
import re
from typing import Any

import numpy as np
import pytest

from autorobotist.design import Body, is_valid, sample_body
from autorobotist.llm import ERR_BAD_CONTEXT, LLMRequest, OfflineBackend
from autorobotist.llm.offline import body_descriptors, classify_structure, target_distance, text_targets

# coordinates "(3, 4)", "[2][3]", numeric row/column indices "row 2", "column 4", "col #1"
FORBIDDEN = re.compile(
    r"\(\s*\d+\s*,\s*\d+\s*\)|\[\s*\d+\s*\]\s*\[\s*\d+\s*\]|\b(rows?|columns?|cols?)\s*(index\s*)?#?\s*\d",
    re.IGNORECASE,
)
SNAKE = re.compile(r"^[a-z][a-z0-9]*(_[a-z0-9]+)*$")

ARCH = Body.from_text("RRRRR\nRVRVR\nV...V\nV...V\nH...H")
ARCH2 = Body.from_text("RRRRR\nSVSVS\nV...V\nV...V\nV...V")
ARCH3 = Body.from_text("RRRRR\nRHRHR\nH...H\nV...V\nV...V")
CRAWLER = Body.from_text(".....\n.....\nRRSRR\nSHSHS\nSSSSS")
CRAWLER2 = Body.from_text(".....\n.....\nSRSRS\nSSHSS\nRSSSR")
CRAWLER_ACT = Body.from_text(".....\n.....\nRHSHR\nVHVHV\nSVSVS")
TALL = Body.from_text("..R..\n..V..\n..H..\n..VS.\n..RR.")


def ask(op: str, ctx: dict[str, Any], prompt: str | None = None) -> tuple[dict[str, Any], str]:
    resp = OfflineBackend().complete(LLMRequest(op, prompt if prompt is not None else f"{op}-prompt", ctx))
    assert resp.ok, resp.error
    assert resp.backend == "offline heuristic — no language model" and resp.attempts == 0
    assert resp.tokens_out == len(resp.text) // 4
    return json.loads(resp.text), resp.text


def texts(obj: Any) -> list[str]:
    """Every string in an answer, bodies excluded."""
    if isinstance(obj, str):
        return [obj]
    if isinstance(obj, dict):
        return [t for k, v in obj.items() if k != "body" for t in texts(v)]
    if isinstance(obj, list):
        return [t for v in obj for t in texts(v)]
    return []


def assert_coordinate_free(answer: Any) -> None:
    for t in texts(answer):
        assert not FORBIDDEN.search(t), t


def skill(skill_id: str, structure: str, condition: str, leaves: list | None = None) -> dict[str, Any]:
    return {
        "skill_id": skill_id,
        "l1": {"structure": structure, "condition": condition},
        "top_positive_leaves": leaves or [],
    }


def propose_ctx(parent: Body, slots: list[dict], history: list | None = None, rng=(1, 3)) -> dict[str, Any]:
    return {
        "task": "Walker-v0",
        "task_desc": "walk right",
        "grid_size": parent.size,
        "n_designs": len(slots),
        "mutation_range": list(rng),
        "parent_body": parent.to_list(),
        "parent_fitness": 1.5,
        "slots": slots,
        "history": history or [],
        "reference_bodies": [],
        "transfer": None,
    }


ARCH_COND = "left-right symmetric arch standing on two separated feet with an open gap beneath the span"
CRAWLER_COND = "actuator-rich crawler with a continuous flat underside kept in full ground contact"


# ----- descriptors ---------------------------------------------------------------------------------
def test_descriptors_of_hand_made_bodies():
    d = body_descriptors(ARCH)
    assert d["feet"] == 2 and d["symmetry"] == 1.0 and d["height"] == 1.0 and d["width"] == 1.0
    assert d["actuator_share"] == pytest.approx(8 / 16) and d["h_share"] == pytest.approx(2 / 8)
    assert d["support"] == pytest.approx(0.4) and d["lower_actuation"] > 0.5
    assert classify_structure(d) == "arch"
    c = body_descriptors(CRAWLER)
    assert c["feet"] == 1 and c["support"] == 1.0 and c["height"] == pytest.approx(0.6)
    assert classify_structure(c) == "crawler"
    assert classify_structure(body_descriptors(TALL)) == "column"


def test_text_targets_read_structure_words_and_phrases():
    t = text_targets(ARCH_COND, "arch")
    assert t["feet"] == 2.0 and t["symmetry"] == 0.9
    assert text_targets("asymmetric tail with many actuators")["symmetry"] == 0.5
    assert text_targets("nothing recognisable here") == {}


# ----- general -------------------------------------------------------------------------------------
def test_deterministic_and_prompt_seeded():
    ctx = propose_ctx(ARCH, [{"slot_index": i, "skill_id": None, "l1": None, "leaves": []} for i in range(3)])
    a = OfflineBackend().complete(LLMRequest("propose", "P", ctx)).text
    b = OfflineBackend().complete(LLMRequest("propose", "P", json.loads(json.dumps(ctx)))).text
    assert a == b
    others = {OfflineBackend().complete(LLMRequest("propose", f"P{i}", ctx)).text for i in range(5)}
    assert len(others) > 1


def test_unknown_operation_raises_and_bad_context_is_an_error_response():
    with pytest.raises(ValueError, match="unknown LLM operation"):
        OfflineBackend().complete(LLMRequest("summarise", "p", {}))
    resp = OfflineBackend().complete(LLMRequest("propose", "p", {"grid_size": 5}))
    assert not resp.ok and resp.error_kind == ERR_BAD_CONTEXT and "parent_body" in resp.error


# ----- propose_init --------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [5, 10])
def test_propose_init(n):
    ans, _ = ask("propose_init", {"task": "Walker-v0", "task_desc": "walk", "grid_size": n, "n_designs": 12})
    designs = ans["designs"]
    assert len(designs) == 12 and all(set(d) == {"body", "reasoning"} for d in designs)
    bodies = [Body.from_list(d["body"]) for d in designs]
    assert all(is_valid(b, n) for b in bodies) and len({b.hash for b in bodies}) == 12
    assert len({classify_structure(body_descriptors(b)) for b in bodies}) >= 4  # diverse structures
    assert_coordinate_free(ans)


# ----- propose -------------------------------------------------------------------------------------
@pytest.mark.parametrize(("size", "mrange"), [(5, (1, 3)), (10, (1, 10))])
def test_propose_bodies_valid_within_range_and_new(size, mrange):
    rng = np.random.default_rng(size)
    parent = sample_body(size, rng)
    history = []
    for _ in range(3):
        child = parent
        while child == parent or not is_valid(child):
            g = parent.grid.copy()
            g[rng.integers(size), rng.integers(size)] = rng.integers(1, 5)
            child = Body(g)
        history.append({"child_body": child.to_list(), "child_fitness": 1.0, "voxel_diff": 1})
    leaves = [
        {
            "leaf_id": "pos_0",
            "polarity": "positive",
            "claim": "more_actuators",
            "description": "x",
            "avg_gain": 0.4,
            "support": 3,
        },
        {
            "leaf_id": "pos_1",
            "polarity": "positive",
            "claim": "restored_symmetry",
            "description": "y",
            "avg_gain": 0.1,
            "support": 1,
        },
        {
            "leaf_id": "neg_0",
            "polarity": "negative",
            "claim": "broken_symmetry",
            "description": "z",
            "avg_gain": -0.5,
            "support": 2,
        },
    ]
    slots = [
        {
            "slot_index": 0,
            "skill_id": "sym_arch",
            "l1": {"structure": "arch", "condition": ARCH_COND},
            "leaves": leaves,
        },
        {
            "slot_index": 1,
            "skill_id": "act_crawler",
            "l1": {"structure": "crawler", "condition": CRAWLER_COND},
            "leaves": [],
        },
        {
            "slot_index": 2,
            "skill_id": "sym_arch",
            "l1": {"structure": "arch", "condition": ARCH_COND},
            "leaves": leaves,
        },
        {"slot_index": 3, "skill_id": None, "l1": None, "leaves": []},
    ]
    ans, _ = ask("propose", propose_ctx(parent, slots, history, mrange))
    designs = ans["designs"]
    assert [d["slot_index"] for d in designs] == [0, 1, 2, 3]
    seen = {parent.hash} | {Body.from_list(h["child_body"]).hash for h in history}
    for d, slot in zip(designs, slots, strict=True):
        assert set(d) == {"slot_index", "body", "reasoning", "based_on_skill", "intended_leaf_id"}
        body = Body.from_list(d["body"])
        assert is_valid(body, size)
        assert mrange[0] <= len(parent.diff(body)) <= mrange[1]
        assert body.hash not in seen
        seen.add(body.hash)
        assert d["based_on_skill"] == slot["skill_id"]
        positive = {lf["leaf_id"] for lf in slot["leaves"] if lf["polarity"] == "positive"}
        assert d["intended_leaf_id"] in positive if positive else d["intended_leaf_id"] is None
    assert_coordinate_free(ans)


def test_propose_moves_parent_toward_the_skill():
    target = text_targets(CRAWLER_COND, "crawler")
    parent_dist = target_distance(body_descriptors(ARCH), target)
    slots = [
        {
            "slot_index": i,
            "skill_id": "act_crawler",
            "l1": {"structure": "crawler", "condition": CRAWLER_COND},
            "leaves": [],
        }
        for i in range(4)
    ]
    for p in range(3):
        ans, _ = ask("propose", propose_ctx(ARCH, slots), prompt=f"toward-{p}")
        for d in ans["designs"]:
            assert target_distance(body_descriptors(Body.from_list(d["body"])), target) < parent_dist


def test_propose_leaf_steers_the_edit():
    leaf = {
        "leaf_id": "pos_0",
        "polarity": "positive",
        "claim": "more_actuators",
        "description": "",
        "avg_gain": 0.5,
        "support": 4,
    }
    slots = [
        {
            "slot_index": 0,
            "skill_id": "s",
            "l1": {"structure": "crawler", "condition": "crawler body"},
            "leaves": [leaf],
        }
    ]
    before = body_descriptors(CRAWLER)["actuator_share"]
    for p in range(3):
        ans, _ = ask("propose", propose_ctx(CRAWLER, slots), prompt=f"leaf-{p}")
        d = ans["designs"][0]
        assert d["intended_leaf_id"] == "pos_0"
        assert body_descriptors(Body.from_list(d["body"]))["actuator_share"] > before


def test_propose_without_slots_uses_n_designs():
    ctx = propose_ctx(CRAWLER, [])
    ctx["n_designs"] = 3
    ans, _ = ask("propose", ctx)
    assert [d["slot_index"] for d in ans["designs"]] == [0, 1, 2]
    assert all(d["based_on_skill"] is None and d["intended_leaf_id"] is None for d in ans["designs"])


# ----- attribute -----------------------------------------------------------------------------------
def test_attribute_routes_to_nearest_skill_or_null():
    ctx = {
        "skills": [
            skill("sym_arch", "arch", ARCH_COND),
            skill("act_crawler", "crawler", CRAWLER_COND),
            skill("llm_made", "spiral", "a whimsical spiral of unknown words"),
        ],
        "designs": [
            {"local_index": 0, "body": ARCH.to_list()},
            {"local_index": 1, "body": CRAWLER_ACT.to_list()},
            {"local_index": 2, "body": TALL.to_list()},
        ],
    }
    ans, _ = ask("attribute", ctx)
    got = {a["local_index"]: a["skill_id"] for a in ans["assignments"]}
    assert got == {0: "sym_arch", 1: "act_crawler", 2: None}
    assert all(set(a) == {"local_index", "skill_id", "reason"} and a["reason"] for a in ans["assignments"])
    assert_coordinate_free(ans)


# ----- add -----------------------------------------------------------------------------------------
def _obs(bodies: list[Body], start: int, gain: float) -> list[dict[str, Any]]:
    return [
        {"obs_id": start + i, "body": b.to_list(), "fitness": 2.0 + gain, "gain": gain} for i, b in enumerate(bodies)
    ]


def test_add_creates_an_l1_from_the_high_low_contrast():
    ctx = {
        "task": "Walker-v0",
        "high": _obs([ARCH, ARCH2, ARCH3], 10, 0.5),
        "low": _obs([CRAWLER, CRAWLER2], 20, -0.5),
        "existing": [skill("act_crawler", "crawler", CRAWLER_COND)],
    }
    ans, _ = ask("add", ctx)
    dec = ans["decision"]
    assert set(dec) == {"action", "inspired_obs_ids", "skill", "reasoning"} and dec["action"] == "add"
    sk = dec["skill"]
    assert set(sk) == {"skill_id", "task_family", "condition", "l1", "l2", "l3"}
    assert SNAKE.match(sk["skill_id"]) and len(sk["skill_id"].split("_")) <= 3 and sk["skill_id"] != "act_crawler"
    assert sk["task_family"] == ["Walker-v0"] and sk["l1"]["structure"] == "arch"
    assert sk["condition"] == sk["l1"]["condition"] and 10 <= len(sk["condition"].split()) <= 25
    assert sk["l2"] == {"positive": [], "negative": [], "next_leaf_id_counter": 0}
    assert sk["l3"] == {"observations": [], "next_obs_id_counter": 0}
    assert set(dec["inspired_obs_ids"]) <= {10, 11, 12} and len(dec["inspired_obs_ids"]) >= 2
    r = dec["reasoning"]
    assert set(r) == {
        "supporting_high_labels",
        "contrast_signal",
        "nearest_existing_skill",
        "duplicate_risk",
        "why_add_or_no_add",
    }
    assert r["duplicate_risk"] in {"none", "low"}
    assert_coordinate_free(ans)
    # the new skill's text maps back to targets the examples fit
    t = text_targets(sk["l1"]["condition"], sk["l1"]["structure"])
    assert t["feet"] == 2.0 and target_distance(body_descriptors(ARCH), t) < 0.12


def test_add_declines_duplicates_and_thin_evidence():
    high = _obs([ARCH, ARCH2, ARCH3], 0, 0.5)
    dup = {
        "task": "Walker-v0",
        "high": high,
        "low": _obs([CRAWLER], 9, -1.0),
        "existing": [skill("sym_arch", "arch", ARCH_COND)],
    }
    ans, _ = ask("add", dup)
    dec = ans["decision"]
    assert dec["action"] == "no_add" and dec["skill"] is None and dec["inspired_obs_ids"] == []
    assert dec["reasoning"]["nearest_existing_skill"] == "sym_arch" and dec["reasoning"]["duplicate_risk"] == "high"
    thin = {
        "task": "Walker-v0",
        "high": _obs([ARCH], 0, 0.5) + _obs([ARCH2], 1, -0.1),
        "low": [],
        "existing": [],
    }
    assert ask("add", thin)[0]["decision"]["action"] == "no_add"


# ----- diagnose ------------------------------------------------------------------------------------
def test_diagnose_leaf_decisions():
    more_act = Body.from_text(".....\n.....\nRRSRR\nSHHHS\nSSSSS")  # CRAWLER with one soft -> H
    more_act2 = Body.from_text(".....\n.....\nRRSRR\nHHSHH\nSSSSS")
    tiny = Body.from_text(".....\n.....\nRRSRR\nSHSHS\nSSSSR")
    gap = Body.from_text(".....\n.....\nRRSRR\nSHSHS\nSS.SS")  # CRAWLER with a gap in its base
    leaves = [
        {
            "leaf_id": "pos_0",
            "polarity": "positive",
            "claim": "wider_ground_contact",
            "description": "",
            "avg_gain": 0.2,
            "support": 2,
        }
    ]
    unassigned = [
        {
            "obs_id": 1,
            "body": more_act.to_list(),
            "parent_body": CRAWLER.to_list(),
            "fitness": 3.0,
            "gain": 0.6,
        },
        {"obs_id": 2, "body": ARCH.to_list(), "parent_body": CRAWLER.to_list(), "fitness": 0.5, "gain": -2.0},
        {
            "obs_id": 3,
            "body": tiny.to_list(),
            "parent_body": CRAWLER.to_list(),
            "fitness": 2.5,
            "gain": -0.05,
        },
        {"obs_id": 4, "body": CRAWLER.to_list(), "parent_body": gap.to_list(), "fitness": 2.6, "gain": 0.3},
    ]
    ctx = {
        "skill_id": "act_crawler",
        "l1_condition": CRAWLER_COND,
        "leaves": leaves,
        "unassigned": unassigned,
        "context_obs": [],
        "gen_mean": 2.0,
        "gen_p25": 1.5,
    }
    ans, _ = ask("diagnose", ctx)
    assert set(ans) == {"leaf_assignments", "standalone_new_leaves"}
    by = {a["obs_id"]: a for a in ans["leaf_assignments"]}
    assert by[1]["decision"] == "new_leaf" and by[1]["polarity"] == "positive"
    assert by[2]["decision"] == "new_leaf" and by[2]["polarity"] == "negative"
    assert by[3] == {"obs_id": 3, "decision": "no_leaf"}
    assert by[4]["decision"] == "match_existing" and by[4]["leaf_id"] == "pos_0"
    assert by[4]["description_update"] == {"mode": None, "text": None}
    for a in ans["leaf_assignments"]:
        if a["decision"] == "new_leaf":
            assert set(a) == {"obs_id", "decision", "polarity", "claim", "description"}
            assert SNAKE.match(a["claim"]) and 1 <= len(a["claim"].split("_")) <= 4 and a["description"]
    assert_coordinate_free(ans)
    # two observations sharing a not-yet-captured change become one standalone leaf
    ctx["unassigned"] = [
        {
            "obs_id": 7,
            "body": more_act.to_list(),
            "parent_body": CRAWLER.to_list(),
            "fitness": 3.0,
            "gain": 0.6,
        },
        {
            "obs_id": 8,
            "body": more_act2.to_list(),
            "parent_body": CRAWLER.to_list(),
            "fitness": 3.1,
            "gain": 0.5,
        },
    ]
    ans, _ = ask("diagnose", ctx)
    assert ans["leaf_assignments"] == []
    (leaf,) = ans["standalone_new_leaves"]
    assert set(leaf) == {"polarity", "claim", "description", "supporting_obs_ids"}
    assert leaf["polarity"] == "positive" and leaf["supporting_obs_ids"] == [7, 8]
    assert_coordinate_free(ans)


# ----- merge ---------------------------------------------------------------------------------------
def test_merge_clusters_only_same_word_same_traits():
    skills = [
        {
            "skill_id": "sym_arch",
            "task_family": ["Walker-v0"],
            "l1": {"structure": "arch", "condition": ARCH_COND},
        },
        {
            "skill_id": "mirror_arch",
            "task_family": ["Walker-v0"],
            "l1": {
                "structure": "Arch",
                "condition": "mirror-symmetric arch on two separated feet with a gap beneath",
            },
        },
        {
            "skill_id": "rigid_arch",
            "task_family": ["Walker-v0"],
            "l1": {
                "structure": "arch",
                "condition": "rigid-braced, actuator-rich arch on two separated feet",
            },
        },
        {
            "skill_id": "act_crawler",
            "task_family": ["Walker-v0"],
            "l1": {"structure": "crawler", "condition": CRAWLER_COND},
        },
        {
            "skill_id": "other_task_arch",
            "task_family": ["Pusher-v0"],
            "l1": {"structure": "arch", "condition": ARCH_COND},
        },
    ]
    ans, _ = ask("merge", {"skills": skills})
    assert ans == {
        "clusters": [
            {
                "group_label": "sym_arch",
                "skill_ids": ["sym_arch", "mirror_arch"],
                "reason": ans["clusters"][0]["reason"],
            }
        ]
    }
    assert_coordinate_free(ans)
    assert ask("merge", {"skills": skills[2:4]})[0] == {"clusters": []}


# ----- a short closed loop ------------------------------------------------------------------------
def test_closed_loop_answers_stay_schema_valid():
    """init -> propose -> add -> attribute -> diagnose on a toy fitness, every answer parseable."""

    def fitness(b: Body) -> float:
        d = body_descriptors(b)
        return 2 * d["actuator_share"] + d["symmetry"] + (d["feet"] == 2)

    init, _ = ask("propose_init", {"task": "Walker-v0", "task_desc": "walk", "grid_size": 5, "n_designs": 6})
    pop = sorted(((Body.from_list(d["body"]) for d in init["designs"])), key=fitness, reverse=True)
    skills: list[dict[str, Any]] = []
    for gen in range(4):
        parent = pop[gen % 3]
        slots = [
            {
                "slot_index": i,
                "skill_id": s["skill_id"] if s else None,
                "l1": s["l1"] if s else None,
                "leaves": [],
            }
            for i, s in enumerate(((skills or [None]) * 8)[:8])
        ]
        ans, _ = ask("propose", propose_ctx(parent, slots), prompt=f"loop-{gen}")
        obs = [
            {
                "obs_id": gen * 10 + i,
                "body": d["body"],
                "parent_body": parent.to_list(),
                "fitness": fitness(Body.from_list(d["body"])),
                "gain": fitness(Body.from_list(d["body"])) - fitness(parent),
            }
            for i, d in enumerate(ans["designs"])
        ]
        obs.sort(key=lambda o: -o["fitness"])
        add, _ = ask(
            "add",
            {"task": "Walker-v0", "high": obs[:4], "low": obs[4:], "existing": skills},
            prompt=f"add-{gen}",
        )
        if add["decision"]["action"] == "add":
            sk = add["decision"]["skill"]
            skills.append({"skill_id": sk["skill_id"], "l1": sk["l1"], "top_positive_leaves": []})
        att, _ = ask(
            "attribute",
            {"skills": skills, "designs": [{"local_index": i, "body": o["body"]} for i, o in enumerate(obs)]},
            prompt=f"att-{gen}",
        )
        assert len(att["assignments"]) == len(obs)
        for s in skills:
            ask(
                "diagnose",
                {
                    "skill_id": s["skill_id"],
                    "l1_condition": s["l1"]["condition"],
                    "leaves": [],
                    "unassigned": obs,
                    "context_obs": [],
                    "gen_mean": 1.0,
                    "gen_p25": 0.5,
                },
                prompt=f"diag-{gen}-{s['skill_id']}",
            )
        pop = sorted([*pop, *(Body.from_list(o["body"]) for o in obs)], key=fitness, reverse=True)
    assert skills, "the offline backend never added a skill in four generations"


def test_propose_init_of_a_transfer_run_instantiates_the_imported_archetypes():
    """Issue 12, item 5: half of a transfer run's cold start follows the imported skills' L1."""
    ctx = {"task": "Walker-v0", "task_desc": "walk", "grid_size": 10, "n_designs": 8,
           "skills": [{"skill_id": "tall_column", "leaves": [],
                       "l1": {"structure": "column", "condition": "one tall column of actuators on a wide foot"}}]}
    backend = OfflineBackend()
    words = [classify_structure(body_descriptors(Body.from_list(d["body"])))
             for d in json.loads(backend.complete(LLMRequest("propose_init", "p", ctx)).text)["designs"]]
    assert words[:4] == ["column"] * 4
    ctx.pop("skills")
    plain = [classify_structure(body_descriptors(Body.from_list(d["body"])))
             for d in json.loads(backend.complete(LLMRequest("propose_init", "p", ctx)).text)["designs"]]
    assert plain.count("column") < 4
