"""Rule-text granularity and naming validators."""

from __future__ import annotations

import pytest

from autorobotist.skills.rules import (
    claim_violations,
    condition_violations,
    group_label_violations,
    normalise_name,
    rule_text_violations,
    skill_id_violations,
    structure_violations,
    word_count,
)

FORBIDDEN = [
    "set the voxel at (5,4) to rigid",
    "place an actuator at ( 2 , 3 )",
    "voxel at 3,2 should be soft",
    "cell [1][2] is rigid",
    "the cell 3, 2 holds an actuator",
    "an actuator at [1, 2]",
    "keep x=3 empty",
    "row 0 is all rigid",
    "column 4 holds V_ACT",
    "col 3 stays empty",
    "rows 2-3 are soft",
    "put H_ACT in r3c4",
    "fill the 2nd row with soft voxels",
    "the row #2 is solid",
    "use [[1, 1, 1], [3, 0, 3]] as the body",
    "template [0, 1, 1, 1, 0] for the top",
    "0 1 1 1 0\n0 3 0 3 0\n1 1 0 1 1",
    "11111/30303/10001",
]

ALLOWED = [
    "rigid frame in the lower-right corner",
    "soft pads fill the upper half",
    "the leftmost column is a rigid spine",
    "4 H_ACT in a horizontal band",
    "30% RIGID overall",
    "at least 2 anchors touch the ground",
    "U-shape opening upward with a tapered top",
    "anchor connects to lower rail",
    "approximately 3 V_ACT legs under a rigid beam",
    "the bottom two rows form a crawler tread",
    "a 2x2 block of actuators in the centre",
    "the top row is rigid and the bottom 2 rows are soft",
]


@pytest.mark.parametrize("text", FORBIDDEN)
def test_forbidden_rule_text(text: str) -> None:
    assert rule_text_violations(text), text


@pytest.mark.parametrize("text", ALLOWED)
def test_allowed_rule_text(text: str) -> None:
    assert rule_text_violations(text) == [], text


def test_violation_messages_name_the_problem() -> None:
    (msg,) = rule_text_violations("voxel at (5,4)")
    assert "coordinates" in msg and "(5,4)" in msg
    (msg,) = rule_text_violations("row 0 is rigid")
    assert "row/column" in msg
    (msg,) = rule_text_violations("[[1, 1], [3, 3]]")
    assert "matrix" in msg
    assert len(rule_text_violations("row 0 voxel at (1,2)")) == 2


def test_snake_case_claims_with_indices_are_caught() -> None:
    assert claim_violations("row_0_rigid")
    assert claim_violations("r3c4_actuator")
    assert claim_violations("rigid_side_frame") == []
    assert claim_violations("rigid side frame")  # not snake_case
    assert claim_violations("a_b_c_d_e")  # 5 words
    assert claim_violations("")


@pytest.mark.parametrize("sid", ["frame_walker", "tripod", "rigid_side_frame", "arch2_bridge"])
def test_valid_skill_ids(sid: str) -> None:
    assert skill_id_violations(sid) == []


@pytest.mark.parametrize(
    "sid",
    [
        "frame_walker_v2",
        "frame_2",
        "walker_ver3",
        "Frame_Walker",
        "frame walker",
        "four_word_skill_id",
        "",
        "2leg",
    ],
)
def test_invalid_skill_ids(sid: str) -> None:
    assert skill_id_violations(sid)


def test_skill_id_version_message() -> None:
    (msg,) = skill_id_violations("frame_walker_v2")
    assert "version" in msg


def test_condition_word_count() -> None:
    ok = "a rigid horizontal beam carried by two or more actuated legs that push against the ground"
    assert 10 <= word_count(ok) <= 25
    assert condition_violations(ok) == []
    assert condition_violations("too short condition")
    assert condition_violations(" ".join(["word"] * 26))
    assert condition_violations(" ".join(["word"] * 10)) == []
    assert condition_violations(" ".join(["word"] * 25)) == []
    assert condition_violations(ok + " with voxel at (1,2)")
    assert condition_violations(None)


def test_structure_group_label_and_normalise() -> None:
    assert structure_violations("frame") == []
    assert structure_violations("side frame")
    assert structure_violations("")
    assert group_label_violations("leg_frames") == []
    assert group_label_violations("a_b_c_d")
    assert normalise_name("Rigid Side-Frame") == "rigid_side_frame"
