"""The skill library: weights (eq. 1), running means (eq. 2), operations, persistence."""

from __future__ import annotations

import json

import numpy as np
import pytest

from autorobotist.skills.library import (
    ATTEMPT_CAP,
    DuplicateSkillError,
    LibraryError,
    LibraryFormatError,
    Observation,
    SchemaVersionError,
    SkillLibrary,
    base_task,
    sample_skills,
    skill_weight,
)
from autorobotist.skills.parse import (
    AddDecision,
    DescriptionUpdate,
    DiagnoseResult,
    LeafAssignment,
    MergeCluster,
    MergeResult,
    NewSkill,
    StandaloneLeaf,
)

COND = "a rigid horizontal beam carried by two or more actuated legs that push against the ground"
COND2 = "a compact block of actuators wrapped by a soft shell that rolls forward along the floor"
BODY = [[1, 1, 1, 1, 1], [1, 3, 3, 3, 1], [1, 0, 0, 0, 1], [4, 0, 0, 0, 4], [4, 0, 0, 0, 4]]
PARENT = [[1, 1, 1, 1, 1], [1, 3, 3, 3, 1], [1, 0, 0, 0, 1], [1, 0, 0, 0, 1], [4, 0, 0, 0, 4]]


def make_obs(lib: SkillLibrary, gain: float | None, **kw) -> Observation:
    parent_fit = None if gain is None else 1.0
    fit = 1.0 if gain is None else 1.0 + gain
    return lib.new_observation(
        BODY,
        "Walker-v0",
        5,
        fit,
        parent_body=None if gain is None else PARENT,
        parent_fitness=parent_fit,
        **kw,
    )


def lib_with_skill(gains: list[float | None] = ()) -> SkillLibrary:
    lib = SkillLibrary()
    lib.add_skill("beam_walker", ["Walker-v0"], "beam", COND, gen=0)
    for g in gains:
        lib.attribute(make_obs(lib, g), "beam_walker")
    return lib


# ----- eq. 1 -----------------------------------------------------------------------------------
def test_weight_without_evidence_is_one_half() -> None:
    assert skill_weight([]) == 0.5
    assert lib_with_skill().get("beam_walker").weight() == 0.5
    assert skill_weight([None, None]) == 0.5  # gainless observations are not evidence


def test_weight_hand_computations() -> None:
    assert skill_weight([1.0]) == pytest.approx((1 + 0.5) / 3)
    assert skill_weight([4.0]) == pytest.approx((1 + 1) / 3)  # clipped at delta_max
    assert skill_weight([-3.0]) == pytest.approx(1 / 3)  # negative gains clip to 0
    assert skill_weight([1.0, 3.0, -2.0, None]) == pytest.approx((1 + 0.5 + 1 + 0) / (2 + 3))
    assert skill_weight([1.0], delta_max=4.0) == pytest.approx((1 + 0.25) / 3)
    assert lib_with_skill([1.0, 3.0, -2.0, None]).get("beam_walker").weight() == pytest.approx(0.5)


def test_sampling_frequencies_follow_weights() -> None:
    lib = lib_with_skill()
    lib.add_skill("shell_roller", ["Walker-v0"], "shell", COND2, gen=0)
    for _ in range(4):
        lib.attribute(make_obs(lib, 2.0), "shell_roller")
    skills = lib.retrieve("Walker-v0")
    w = lib.weights(skills)
    assert w == pytest.approx([0.5 / (0.5 + 5 / 6), (5 / 6) / (0.5 + 5 / 6)])
    rng = np.random.default_rng(123)
    n = 20_000
    draws = lib.sample(skills, rng, n)
    freq = sum(s.skill_id == "shell_roller" for s in draws) / n
    assert freq == pytest.approx(w[1], abs=0.015)
    # seeded: the same generator state gives the same draws
    a = sample_skills(skills, np.random.default_rng(7), 10)
    b = sample_skills(skills, np.random.default_rng(7), 10)
    assert [s.skill_id for s in a] == [s.skill_id for s in b]
    assert sample_skills(skills, rng, 0) == []
    with pytest.raises(LibraryError):
        sample_skills([], rng, 3)


# ----- eq. 2 -----------------------------------------------------------------------------------
def test_running_mean_of_targeted_leaf() -> None:
    lib = lib_with_skill()
    skill = lib.get("beam_walker")
    leaf = skill.new_leaf("positive", "rigid_side_frame", "rigid frame around the actuators", gen=0)
    assert leaf.leaf_id == "pos_0"
    for g in (1.0, 2.0, 6.0, None):
        obs = make_obs(lib, g, proposed_skill="beam_walker", intended_leaf="pos_0")
        lib.attribute(obs, "beam_walker")
        lib.update_targeted_leaf("beam_walker", "pos_0", obs)
        assert obs.leaf_id == "pos_0"
    assert leaf.support == 3 and leaf.avg_gain == pytest.approx(3.0)
    assert len(leaf.obs_ids) == 4
    # the same observation never counts twice
    assert not leaf.add_evidence(leaf.obs_ids[0], 100.0)
    assert leaf.avg_gain == pytest.approx(3.0)
    with pytest.raises(LibraryError):
        lib.update_targeted_leaf("beam_walker", "pos_9", obs)
    # eq. 2 does not wait for Attribute: a targeted child routed to the pool still updates the rule,
    # but is not assigned to it (it does not live in the skill)
    stray = make_obs(lib, 4.0, proposed_skill="beam_walker", intended_leaf="pos_0")
    lib.attribute(stray, None)
    lib.update_targeted_leaf("beam_walker", "pos_0", stray)
    assert leaf.support == 4 and leaf.avg_gain == pytest.approx(3.25)
    assert stray.obs_id in leaf.obs_ids and stray.leaf_id is None


def test_leaf_ids_share_one_counter() -> None:
    skill = lib_with_skill().get("beam_walker")
    ids = [skill.new_leaf(p, "some_claim", "text", 0).leaf_id for p in ("positive", "negative", "positive")]
    assert ids == ["pos_0", "neg_1", "pos_2"]
    assert skill.next_leaf_id == 3


# ----- observations, attribution, pool ----------------------------------------------------------
def test_observation_gain_and_unique_ids() -> None:
    lib = lib_with_skill()
    cold = make_obs(lib, None, path="init")
    assert cold.gain is None and cold.parent_body is None
    child = make_obs(lib, 0.25)
    assert child.gain == pytest.approx(0.25)
    assert child.obs_id == cold.obs_id + 1
    with pytest.raises(LibraryError):
        make_obs(lib, 0.1, path="C")


def test_attribute_routes_and_refuses_double_attribution() -> None:
    lib = lib_with_skill()
    a, b = make_obs(lib, 0.5), make_obs(lib, -0.5)
    assert lib.attribute(a, "beam_walker") is lib.get("beam_walker")
    assert lib.attribute(b, None) is None
    assert [o.obs_id for o in lib.unassigned] == [b.obs_id]
    assert lib.get("beam_walker").next_obs_id == 1
    with pytest.raises(LibraryError):
        lib.attribute(a, None)
    lib.attribute(b, "beam_walker")  # from the pool into a skill
    assert lib.unassigned == []
    assert lib.find_observation(b.obs_id)[0] == "beam_walker"


def test_reattribution_threshold_and_pass() -> None:
    lib = lib_with_skill()
    obs = [make_obs(lib, 0.1 * i) for i in range(30)]
    for o in obs[:29]:
        lib.attribute(o, None)
    assert not lib.reattribution_due(30)
    lib.attribute(obs[29], None)
    assert lib.reattribution_due(30)
    moved = lib.apply_reattribution({obs[0].obs_id: "beam_walker", obs[1].obs_id: "no_such_skill"}, gen=3)
    assert moved == {obs[0].obs_id: "beam_walker"}
    assert len(lib.unassigned) == 29
    assert not lib.reattribution_due(30)  # reviewed observations wait for 30 new ones
    assert any(e["event"] == "rejected" and e["op"] == "reattribution" for e in lib.audit)
    assert lib.audit[-1]["event"] == "reattribution"


# ----- add ------------------------------------------------------------------------------------
def test_add_skill_born_empty_and_refuses_duplicates() -> None:
    lib = lib_with_skill()
    s = lib.get("beam_walker")
    assert s.positive == [] and s.negative == [] and s.observations == []
    with pytest.raises(DuplicateSkillError):
        lib.add_skill("beam_walker", ["Walker-v0"], "beam", COND, gen=1)
    with pytest.raises(LibraryError, match="version suffix"):
        lib.add_skill("beam_walker_v2", ["Walker-v0"], "beam", COND, gen=1)
    # a condition outside 10-25 words is a warning (issue 12, item 6), coordinates still refuse
    lib.add_skill("short_cond", ["Walker-v0"], "beam", "too short", gen=1)
    with pytest.raises(LibraryError, match="coordinates"):
        lib.add_skill("coord_cond", ["Walker-v0"], "beam", "a rigid voxel at (2,3) holds the actuator band up", gen=1)
    assert lib.audit[0]["event"] == "add"


def test_apply_add_records_refusals() -> None:
    lib = lib_with_skill()
    dup = AddDecision("add", NewSkill("beam_walker", ["Walker-v0"], "beam", COND), [1], {}, "add")
    assert lib.apply_add(dup, gen=2) is None
    assert lib.audit[-1]["event"] == "rejected" and "already exists" in lib.audit[-1]["reason"]
    refused = AddDecision("no_add", None, [], {"duplicate_risk": "high"}, "add", ["duplicate_risk is high"])
    assert lib.apply_add(refused, gen=2) is None
    assert [e["event"] for e in lib.audit[-2:]] == ["rejected", "no_add"]
    ok = AddDecision(
        "add", NewSkill("shell_roller", ["Walker-v0"], "shell", COND2), [4, 5], {"why": "x"}, "add"
    )
    skill = lib.apply_add(ok, gen=2)
    assert skill is not None and skill.inspired_obs_ids == [4, 5] and skill.created_gen == 2


# ----- diagnose -------------------------------------------------------------------------------
def diag(assignments=(), standalone=(), unresolved=()) -> DiagnoseResult:
    return DiagnoseResult(list(assignments), list(standalone), [], [], list(unresolved))


def test_diagnose_match_new_and_description_updates() -> None:
    lib = lib_with_skill([1.0, 2.0, -1.5])
    skill = lib.get("beam_walker")
    o1, o2, o3 = skill.observations
    res = lib.apply_diagnosis(
        "beam_walker",
        diag(
            [
                LeafAssignment(
                    o1.obs_id, "new_leaf", polarity="positive", claim="side_frame", description="frame"
                )
            ]
        ),
        gen=1,
    )
    assert res.created == ["pos_0"] and o1.leaf_id == "pos_0"
    leaf = skill.leaf("pos_0")
    assert leaf.support == 1 and leaf.avg_gain == pytest.approx(1.0)
    res = lib.apply_diagnosis(
        "beam_walker",
        diag(
            [
                LeafAssignment(
                    o2.obs_id,
                    "match_existing",
                    leaf_id="pos_0",
                    description_update=DescriptionUpdate("append", "with soft feet"),
                ),
                LeafAssignment(
                    o3.obs_id,
                    "new_leaf",
                    polarity="negative",
                    claim="hollow_core",
                    description="an empty centre makes the body fold",
                ),
            ]
        ),
        gen=2,
    )
    assert res.matched == [(o2.obs_id, "pos_0")] and res.created == ["neg_1"]
    assert leaf.support == 2 and leaf.avg_gain == pytest.approx(1.5)
    assert leaf.description == "frame with soft feet"
    assert skill.negative[0].leaf_id == "neg_1" and skill.negative[0].avg_gain == pytest.approx(-1.5)
    upd = next(e for e in lib.audit if e["event"] == "leaf_description_update")
    assert upd["old"] == "frame" and upd["new"] == "frame with soft feet"
    o4 = make_obs(lib, 0.5)
    lib.attribute(o4, "beam_walker")
    lib.apply_diagnosis(
        "beam_walker",
        diag(
            [
                LeafAssignment(
                    o4.obs_id,
                    "match_existing",
                    leaf_id="pos_0",
                    description_update=DescriptionUpdate("overwrite", "rigid frame"),
                )
            ]
        ),
        gen=3,
    )
    assert leaf.description == "rigid frame"
    # an observation that already has a leaf is not diagnosed again
    res = lib.apply_diagnosis("beam_walker", diag([LeafAssignment(o1.obs_id, "no_leaf")]), gen=4)
    assert res.rejected and o1.attempts == 0


def test_no_leaf_attempts_cap_at_three() -> None:
    lib = lib_with_skill([0.1])
    skill = lib.get("beam_walker")
    (obs,) = skill.observations
    for gen in range(1, ATTEMPT_CAP + 1):
        assert obs.pending
        res = lib.apply_diagnosis("beam_walker", diag([LeafAssignment(obs.obs_id, "no_leaf")]), gen=gen)
        assert obs.attempts == gen
    assert res.exhausted == [obs.obs_id]
    assert obs.exhausted and obs.leaf_id is None and not obs.pending
    assert skill.pending_observations() == []
    res = lib.apply_diagnosis("beam_walker", diag([LeafAssignment(obs.obs_id, "no_leaf")]), gen=9)
    assert obs.attempts == ATTEMPT_CAP and res.rejected
    assert any(e["event"] == "obs_exhausted" for e in lib.audit)


def test_unresolved_observations_count_as_no_leaf() -> None:
    lib = lib_with_skill([0.1])
    (obs,) = lib.get("beam_walker").observations
    res = lib.apply_diagnosis("beam_walker", diag(unresolved=[obs.obs_id]), gen=1)
    assert res.no_leaf == [obs.obs_id] and obs.attempts == 1


def test_standalone_leaf_needs_two_observations_of_the_skill() -> None:
    lib = lib_with_skill([1.0, 3.0])
    other = make_obs(lib, 2.0)
    lib.attribute(other, None)
    skill = lib.get("beam_walker")
    a, b = skill.observations
    bad = StandaloneLeaf("positive", "twin_legs", "two legs under a beam", [a.obs_id, other.obs_id])
    res = lib.apply_diagnosis("beam_walker", diag(standalone=[bad]), gen=1)
    assert res.created == [] and res.rejected and skill.leaves == []
    good = StandaloneLeaf("positive", "twin_legs", "two legs under a beam", [a.obs_id, b.obs_id])
    res = lib.apply_diagnosis("beam_walker", diag(standalone=[good]), gen=1)
    assert res.created == ["pos_0"]
    leaf = skill.leaf("pos_0")
    assert leaf.support == 2 and leaf.avg_gain == pytest.approx(2.0)
    assert a.leaf_id == b.leaf_id == "pos_0"


# ----- merge ----------------------------------------------------------------------------------
def build_merge_library() -> SkillLibrary:
    lib = SkillLibrary()
    lib.add_skill("beam_walker", ["Walker-v0"], "beam", COND, gen=0)
    lib.add_skill("bridge_legs", ["Walker-v0"], "bridge", COND2, gen=1)
    lib.add_skill("leg_frame", ["Walker-v0"], "frame", COND, gen=2)
    for sid, gains in (("beam_walker", [1.0]), ("bridge_legs", [0.5, 0.7, -0.2]), ("leg_frame", [0.3])):
        for g in gains:
            lib.attribute(make_obs(lib, g), sid)
    for sid in ("beam_walker", "bridge_legs", "leg_frame"):
        s = lib.get(sid)
        lf = s.new_leaf("positive", f"{sid}_pos", "helps", 0)
        s.new_leaf("negative", f"{sid}_neg", "hurts", 0)
        o = s.observations[0]
        lf.add_evidence(o.obs_id, o.gain)
        o.leaf_id = lf.leaf_id
    return lib


def test_merge_preserves_every_leaf_and_observation() -> None:
    lib = build_merge_library()
    before_obs = sorted(o.obs_id for _, o in lib.observations())
    claims = sorted(lf.claim for s in lib.skills.values() for lf in s.leaves)
    out = lib.merge(["beam_walker", "bridge_legs", "leg_frame"], "legged_beam", "same beam on legs", gen=5)
    assert out.survivor == "bridge_legs"  # most observations
    assert sorted(out.absorbed) == ["beam_walker", "leg_frame"]
    assert list(lib.skills) == ["bridge_legs"]
    s = lib.get("bridge_legs")
    assert sorted(o.obs_id for o in s.observations) == before_obs
    assert sorted(lf.claim for lf in s.leaves) == claims
    ids = [lf.leaf_id for lf in s.leaves]
    assert len(set(ids)) == len(ids) == 6
    assert out.leaf_id_map["beam_walker"] == {"pos_0": "pos_2", "neg_1": "neg_3"}
    assert out.leaf_id_map["leg_frame"] == {"pos_0": "pos_4", "neg_1": "neg_5"}
    assert s.next_leaf_id == 6 and s.next_obs_id == 5
    # observations keep pointing at the same (renumbered) leaf
    for o in s.observations:
        if o.leaf_id is not None:
            assert o.obs_id in s.leaf(o.leaf_id).obs_ids
    assert s.merged_from == ["beam_walker", "leg_frame"]
    rec = lib.audit[-1]
    assert rec["event"] == "merge" and rec["group_label"] == "legged_beam"
    assert rec["leaf_id_map"] == out.leaf_id_map
    assert rec["moved_obs_ids"]["beam_walker"] == out.moved_obs_ids["beam_walker"]
    assert rec["absorbed_l1"]["leg_frame"]["structure"] == "frame"


def test_merge_stays_within_one_task_family() -> None:
    lib = build_merge_library()
    lib.add_skill("box_pusher", ["Pusher-v0"], "wedge", COND2, gen=3)
    with pytest.raises(LibraryError, match="task family"):
        lib.merge(["beam_walker", "box_pusher"], "mixed", "x", gen=5)
    with pytest.raises(LibraryError):
        lib.merge(["beam_walker"], "single", "x", gen=5)
    res = lib.apply_merge(
        MergeResult(
            [
                MergeCluster("mixed", ["beam_walker", "box_pusher"]),
                MergeCluster("legged_beam", ["beam_walker", "leg_frame"]),
            ],
            ["clusters[2]: bad"],
        ),
        gen=5,
    )
    assert len(res) == 1 and res[0].survivor == "beam_walker"  # equal evidence: the older skill survives
    assert "box_pusher" in lib and "leg_frame" not in lib
    reasons = [e["reason"] for e in lib.audit if e["event"] == "rejected"]
    assert "clusters[2]: bad" in reasons and any("task family" in r for r in reasons)


# ----- transfer -------------------------------------------------------------------------------
def test_import_drops_l3_keeps_l1_l2() -> None:
    src = build_merge_library()
    dst = SkillLibrary()
    ids = dst.import_library(
        src, gen=0, source={"source_exp": "walker5", "source_grid": 5}, add_tasks=["Walker-v0-10x10"]
    )
    assert ids == sorted(src.skills)
    for sid in ids:
        a, b = src.get(sid), dst.get(sid)
        assert b.imported and b.observations == [] and b.next_obs_id == 0
        assert b.l1 == a.l1
        assert [(lf.leaf_id, lf.claim, lf.support, lf.avg_gain) for lf in b.leaves] == [
            (lf.leaf_id, lf.claim, lf.support, lf.avg_gain) for lf in a.leaves
        ]
        assert all(lf.obs_ids == [] for lf in b.leaves)
        assert b.source["source_exp"] == "walker5" and b.source["skill_id"] == sid
        assert b.scales == [5] and b.weight() == 0.5
        assert a.observations  # the source is untouched
    assert [s.skill_id for s in dst.retrieve("Walker-v0", scale=10, imported_only=True)] == ids
    dst.add_skill("native_frame", ["Walker-v0"], "frame", COND, gen=1)
    assert "native_frame" not in [s.skill_id for s in dst.retrieve("Walker-v0", imported_only=True)]
    assert dst.import_library(src, gen=1) == []  # ids exist already: skipped and recorded
    assert sum(e["event"] == "rejected" for e in dst.audit) == len(ids)


def test_retrieve_by_task_family_and_scale_order() -> None:
    lib = SkillLibrary()
    lib.add_skill("z_frame", ["Walker-v0"], "frame", COND, gen=0)
    lib.add_skill("a_shell", ["Walker-v0"], "shell", COND2, gen=0)
    lib.add_skill("p_wedge", ["Pusher-v0"], "wedge", COND2, gen=0)
    o = lib.new_observation(BODY, "Walker-v0", 5, 1.0)
    lib.attribute(o, "z_frame")
    assert [s.skill_id for s in lib.retrieve("Walker-v0")] == ["a_shell", "z_frame"]
    assert [s.skill_id for s in lib.retrieve("Walker-v0", scale=5)] == ["z_frame", "a_shell"]
    assert [s.skill_id for s in lib.retrieve("Walker-v0-10x10")] == ["a_shell", "z_frame"]
    assert lib.retrieve("Climber-v0") == []
    assert base_task("Walker-v0-10x10") == "Walker-v0"


# ----- persistence ----------------------------------------------------------------------------
def test_json_round_trip(tmp_path) -> None:
    lib = build_merge_library()
    lib.attribute(make_obs(lib, None, path="init"), None)
    lib.note_rejections("propose", ["slot 1: wrong shape"], gen=0)
    path = tmp_path / "lib" / "skills.json"
    lib.save(path)
    text = path.read_text()
    assert "[1, 3, 3, 3, 1]" in text  # one body row per line
    data = json.loads(text)
    assert data["schema_version"] == 1
    assert list(data) == sorted(data)
    again = SkillLibrary.load(path)
    assert again.to_dict() == lib.to_dict()
    assert again.to_json() == text
    other = SkillLibrary()
    other.load_state_dict(lib.state_dict())
    assert other.to_dict() == lib.to_dict()


def test_snapshot_is_independent() -> None:
    lib = build_merge_library()
    snap = lib.snapshot()
    lib.get("beam_walker").positive[0].avg_gain = 99.0
    lib.merge(["beam_walker", "leg_frame"], "x", "y", gen=1)
    assert snap.get("beam_walker").positive[0].avg_gain != 99.0
    assert "leg_frame" in snap


def test_schema_version_errors(tmp_path) -> None:
    d = build_merge_library().to_dict()
    missing = dict(d)
    del missing["schema_version"]
    with pytest.raises(SchemaVersionError, match="schema_version"):
        SkillLibrary.from_dict(missing)
    with pytest.raises(SchemaVersionError, match="newer"):
        SkillLibrary.from_dict({**d, "schema_version": 2})
    with pytest.raises(SchemaVersionError, match="unknown"):
        SkillLibrary.from_dict({**d, "schema_version": 0})
    with pytest.raises(SchemaVersionError):
        SkillLibrary.from_dict({**d, "schema_version": "1"})
    p = tmp_path / "old.json"
    p.write_text(json.dumps(missing))
    with pytest.raises(SchemaVersionError, match=str(p.name)):
        SkillLibrary.load(p)


def test_format_errors(tmp_path) -> None:
    d = build_merge_library().to_dict()
    bad = json.loads(json.dumps(d))
    del bad["skills"]["beam_walker"]["l1"]
    with pytest.raises(LibraryFormatError, match="l1"):
        SkillLibrary.from_dict(bad)
    bad = json.loads(json.dumps(d))
    bad["skills"]["beam_walker"]["colour"] = "red"
    with pytest.raises(LibraryFormatError, match="colour"):
        SkillLibrary.from_dict(bad)
    bad = json.loads(json.dumps(d))
    bad["unassigned"] = [bad["skills"]["beam_walker"]["observations"][0]]
    with pytest.raises(LibraryFormatError, match="more than once"):
        SkillLibrary.from_dict(bad)
    bad = json.loads(json.dumps(d))
    bad["skills"]["beam_walker"]["skill_id"] = "beam_walker_v2"
    with pytest.raises(LibraryFormatError, match="version suffix"):
        SkillLibrary.from_dict(bad)
    p = tmp_path / "broken.json"
    p.write_text("{not json")
    with pytest.raises(LibraryFormatError, match="not valid JSON"):
        SkillLibrary.load(p)
    with pytest.raises(LibraryFormatError, match="no such"):
        SkillLibrary.load(tmp_path / "missing.json")


def test_context_views() -> None:
    lib = build_merge_library()
    s = lib.get("bridge_legs")
    brief = s.brief()
    assert set(brief) == {"skill_id", "l1", "top_positive_leaves"}
    assert set(brief["top_positive_leaves"][0]) == {
        "leaf_id",
        "polarity",
        "claim",
        "description",
        "avg_gain",
        "support",
    }
    assert s.slot_view(3)["slot_index"] == 3 and len(s.slot_view(3)["leaves"]) == 2
    assert s.family_view()["task_family"] == ["Walker-v0"]
    assert set(s.observations[0].view()) == {"obs_id", "body", "parent_body", "fitness", "gain"}
    assert lib.known_leaves()["bridge_legs"] == {"pos_0", "neg_1"}


# ----- contradictory rules (issue 12, item 7) ----------------------------------------------------
def test_a_claim_held_with_both_polarities_is_folded_into_one_rule_with_the_sign_of_the_evidence() -> None:
    lib = lib_with_skill([0.6, 0.2, -1.4])
    skill = lib.get("beam_walker")
    o1, o2, o3 = skill.observations
    lib.apply_diagnosis("beam_walker", diag([
        LeafAssignment(o1.obs_id, "new_leaf", polarity="positive", claim="more_actuators", description="more muscle"),
    ]), gen=1)
    lib.apply_diagnosis("beam_walker", diag([
        LeafAssignment(o2.obs_id, "match_existing", leaf_id="pos_0"),
        LeafAssignment(o3.obs_id, "new_leaf", polarity="negative", claim="More-Actuators", description="too much"),
    ]), gen=2)
    # one rule: pooled support 3, mean gain (0.6 + 0.2 - 1.4) / 3 < 0, so it is the negative leaf that survives
    assert skill.contradictions() == []
    assert [lf.leaf_id for lf in skill.leaves] == ["neg_1"]
    neg = skill.leaf("neg_1")
    assert neg.support == 3 and neg.avg_gain == pytest.approx(-0.2)
    assert sorted(neg.obs_ids) == sorted([o1.obs_id, o2.obs_id, o3.obs_id])
    assert {o.leaf_id for o in skill.observations} == {"neg_1"}
    ev = [a for a in lib.audit if a["event"] == "contradiction_resolved"]
    assert len(ev) == 1 and ev[0]["leaf_id_map"] == {"pos_0": "neg_1"} and len(ev[0]["folded"]) == 2


def test_a_positive_majority_keeps_the_positive_rule_and_contradictions_are_listed() -> None:
    lib = lib_with_skill([0.9, 0.8, -0.1])
    skill = lib.get("beam_walker")
    o1, o2, o3 = skill.observations
    pos = skill.new_leaf("positive", "side_frame", "frame", 0)
    neg = skill.new_leaf("negative", "side_frame", "frame fails", 0)
    for o in (o1, o2):
        pos.add_evidence(o.obs_id, o.gain)
    neg.add_evidence(o3.obs_id, o3.gain)
    assert skill.contradictions() == [[pos, neg]]  # what the browsers flag in an old library
    lib.resolve_contradictions("beam_walker", gen=3)
    assert skill.leaves == [pos] and pos.support == 3 and pos.avg_gain == pytest.approx(1.6 / 3)


# ----- issue 17: rule polarity is revisited ---------------------------------------------------------------
def test_a_positive_rule_driven_below_zero_by_eq2_is_contested_and_prompts_list_it_apart() -> None:
    from autorobotist.skills.prompts import render_operation
    from autorobotist.skills.records import CONTEST_SUPPORT

    lib = lib_with_skill()
    s = lib.get("beam_walker")
    good = s.new_leaf("positive", "wide_feet", "Feet spread across the whole base helped the walker.", 0)
    s.new_leaf("positive", "stiff_beam", "A stiff rigid beam on top carried the legs well.", 0)
    for i in range(CONTEST_SUPPORT):
        lib.update_targeted_leaf(s, good.leaf_id, make_obs(lib, -0.5 if i else 0.2))
        assert good.contested == (i == CONTEST_SUPPORT - 1)  # ḡ < 0 and support ≥ 5 only at the end
    events = [e for e in lib.audit if e["event"] == "rule_contested"]
    assert len(events) == 1 and events[0]["leaf_id"] == good.leaf_id and events[0]["support"] == CONTEST_SUPPORT
    assert [lf.leaf_id for lf in s.top_positive_leaves()] == ["pos_1"]  # Attribute / Add no longer see it
    ctx = {"task": "Walker-v0", "task_desc": "walk", "grid_size": 5, "n_designs": 1, "mutation_range": [1, 3],
           "parent_body": PARENT, "parent_fitness": 1.0, "slots": [s.slot_view(0)], "history": [],
           "reference_bodies": [], "transfer": None}
    prompt = render_operation("propose", ctx)
    positive = prompt.split("L2 positive rules:")[1].split("L2 negative rules:")[0]
    assert "wide_feet" not in positive and "stiff_beam" in positive
    assert "L2 contested rules" in prompt and "wide_feet (stated positive)" in prompt
    for _ in range(10):  # the evidence turns again: uncontested, and it says so
        lib.update_targeted_leaf(s, good.leaf_id, make_obs(lib, 2.0))
    assert not good.contested and lib.audit[-1]["event"] == "rule_uncontested"
    from autorobotist.report.sections import _audit

    rows = [r for r in _audit(lib)["rows"] if r["kind"] in ("rule_contested", "rule_uncontested")]
    assert [r["kind"] for r in rows] == ["rule_contested", "rule_uncontested"] and "wide_feet" in rows[0]["text"]


def test_the_offline_heuristic_neither_targets_nor_avoids_a_contested_rule() -> None:
    from autorobotist.llm import LLMRequest, make_backend

    lib = lib_with_skill()
    s = lib.get("beam_walker")
    lf = s.new_leaf("positive", "wide_feet", "Feet spread across the whole base helped the walker.", 0)
    lf.support, lf.avg_gain = 8, -0.7
    ctx = {"task": "Walker-v0", "task_desc": "walk", "grid_size": 5, "n_designs": 3, "mutation_range": [1, 3],
           "parent_body": BODY, "parent_fitness": 1.0, "slots": [s.slot_view(i) for i in range(3)], "history": [],
           "reference_bodies": [], "transfer": None}
    text = make_backend("offline").complete(LLMRequest("propose", "p", ctx, {})).text
    assert [d["intended_leaf_id"] for d in json.loads(text)["designs"]] == [None, None, None]


def test_import_folds_old_contradictions_and_lists_cross_skill_ones() -> None:
    src = lib_with_skill()
    src.add_skill("shell_roller", ["Walker-v0"], "shell", COND2, gen=0)
    a, b = src.get("beam_walker"), src.get("shell_roller")
    a.new_leaf("positive", "wide_feet", "Feet spread across the whole base helped the walker.", 0).support = 3
    a.new_leaf("negative", "wide_feet", "Feet spread across the whole base slowed the walker.", 0).support = 1
    b.new_leaf("negative", "wide_feet", "Wide feet kept the shell from rolling forward.", 0).support = 4
    a.positive[0].avg_gain, a.negative[0].avg_gain, b.negative[0].avg_gain = 0.5, -0.1, -0.3
    assert len(a.contradictions()) == 1  # an old library: not folded when it was written
    dst = SkillLibrary()
    dst.import_library(src, 0, {"experiment": "old"})
    assert dst.get("beam_walker").contradictions() == []  # folded on import
    assert [e["event"] for e in dst.audit].count("contradiction_resolved") == 1
    clash = [e for e in dst.audit if e["event"] == "import_contradictions"]
    assert clash and clash[0]["contradictions"][0]["claim"] == "wide_feet"
    assert {r["skill_id"] for r in clash[0]["contradictions"][0]["rules"]} == {"beam_walker", "shell_roller"}
    assert dst.cross_skill_contradictions("Walker-v0") == clash[0]["contradictions"]
