"""Hostile values anywhere in a model's answer: every parser answers a result or a ParseError, nothing else.

Issue 21: a voxel of ``10**30`` (or ``1e30``, or the string ``"1000…0"``) in a Propose answer made
``Body`` raise ``TypeError`` and killed the run.  Here each leaf of a valid answer of every operation
is replaced in turn by each hostile value, and the parser must not raise anything but
:class:`ParseError` (which the agent turns into one failed call).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from autorobotist.skills.parse import (
    ParseError,
    parse_add,
    parse_attribute,
    parse_body,
    parse_diagnose,
    parse_merge,
    parse_propose,
    parse_propose_init,
)

CHILD = [[1, 1, 1, 1, 1], [1, 3, 3, 3, 1], [1, 0, 0, 0, 1], [4, 0, 0, 0, 4], [4, 0, 0, 0, 4]]
KNOWN = {"beam_walker": {"pos_0", "neg_1"}}
COND = "a rigid horizontal beam carried by two or more actuated legs that push against the ground"
BIG_DIGITS = "1" + "0" * 400

#: Values a hostile or broken endpoint may put anywhere (as JSON text they are written verbatim).
HOSTILE_VALUES: list[str] = [
    str(10**30), "1e30", "-1e308", "1e400", json.dumps(BIG_DIGITS), json.dumps(BIG_DIGITS + ".0"),
    json.dumps("1" * 5000), "1" + "0" * 5000, "NaN", "Infinity", "-Infinity", "true", "null", '"x"', "[]",
    "{}", "[[[[[[1]]]]]]", json.dumps([[10**30] * 5] * 5), json.dumps([[1e30] * 5] * 5),
    json.dumps([[BIG_DIGITS] * 5] * 5), json.dumps([[True] * 5] * 5), json.dumps([["a"] * 5] * 5),
    json.dumps(" ".join([BIG_DIGITS] * 5)), "[" * 3000 + "]" * 3000, str(2**64), str(-(2**63) - 1),
]


def _leaves(obj: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    """Every position in ``obj`` (containers included), as key paths."""
    yield path
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, (*path, i))


_MARK = "@@HOSTILE@@"


def _substituted(doc: Any, path: tuple[Any, ...], raw: str) -> str:
    """``doc`` as JSON text with the value at ``path`` written as the raw JSON text ``raw``."""
    if not path:
        return raw
    copy = json.loads(json.dumps(doc))
    node = copy
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = _MARK
    return json.dumps(copy).replace(json.dumps(_MARK), raw)


def _design(slot: int) -> dict[str, Any]:
    return {"slot_index": slot, "body": CHILD, "reasoning": "r", "based_on_skill": "beam_walker",
            "intended_leaf_id": "pos_0"}


_ADD = {"decision": {
    "action": "add", "inspired_obs_ids": [3, 4],
    "skill": {"skill_id": "legged_beam", "task_family": ["Walker-v0"], "condition": COND,
              "l1": {"structure": "beam", "condition": COND},
              "l2": {"positive": [], "negative": [], "next_leaf_id_counter": 0},
              "l3": {"observations": [], "next_obs_id_counter": 0}},
    "reasoning": {"duplicate_risk": "low", "nearest_existing_skill": None, "why_add_or_no_add": "clear"}}}
_DIAGNOSE = {
    "leaf_assignments": [
        {"obs_id": 1, "decision": "match_existing", "leaf_id": "pos_0",
         "description_update": {"mode": "append", "text": "with soft feet"}},
        {"obs_id": 2, "decision": "new_leaf", "polarity": "positive", "claim": "twin_legs",
         "description": "two actuated legs under the beam"},
    ],
    "standalone_new_leaves": [{"polarity": "positive", "claim": "wide_stance", "description": "legs at the edges",
                               "supporting_obs_ids": [1, 2]}],
}

#: (name, valid answer document, parser of the answer text)
PARSERS: list[tuple[str, Any, Callable[[str], object]]] = [
    ("propose", {"designs": [_design(0), _design(1)]},
     lambda t: parse_propose(t, 2, 5, KNOWN, {0: "beam_walker", 1: None})),
    ("propose_init", {"designs": [{"body": CHILD, "reasoning": "a"}, {"body": CHILD}]},
     lambda t: parse_propose_init(t, 2, 5)),
    ("attribute", {"assignments": [{"local_index": 0, "skill_id": "beam_walker", "reason": "beam"},
                                   {"local_index": 1, "skill_id": None}]},
     lambda t: parse_attribute(t, 2, KNOWN)),
    ("add", _ADD, lambda t: parse_add(t, ["beam_walker"], {3: 0.5, 4: 1.2}, task="Walker-v0")),
    ("diagnose", _DIAGNOSE,
     lambda t: parse_diagnose(t, obs_ids=[1, 2], leaf_ids={"pos_0"}, gains={1: 0.5, 2: 0.3})),
    ("merge", {"clusters": [{"group_label": "legged_beam", "skill_ids": ["a", "b"], "reason": "same"}]},
     lambda t: parse_merge(t, ["a", "b", "c"])),
]


@pytest.mark.parametrize(("name", "doc", "parse"), PARSERS, ids=[p[0] for p in PARSERS])
def test_every_parser_survives_a_hostile_value_at_every_position(name, doc, parse) -> None:
    parse(json.dumps(doc))  # the unmodified answer is valid
    crashes: list[str] = []
    for path in _leaves(doc):
        for raw in HOSTILE_VALUES:
            try:
                parse(_substituted(doc, path, raw))
            except ParseError:
                pass
            except Exception as exc:  # the point of the test
                crashes.append(f"{path} = {raw[:40]}: {type(exc).__name__}: {str(exc)[:100]}")
    assert crashes == [], f"{len(crashes)} crashes, first: {crashes[:5]}"


@pytest.mark.parametrize("value", [
    [[10**30] * 5] * 5, [[1e30] * 5] * 5, [[BIG_DIGITS] * 5] * 5, [[BIG_DIGITS + ".0"] * 5] * 5,
    [["1" * 5000] * 5] * 5, [[-(10**30)] * 5] * 5, [[2**64] * 5] * 5, [[float("nan")] * 5] * 5,
    [[True] * 5] * 5, [[[1]] * 5] * 5, [["abc"] * 5] * 5, [" ".join([BIG_DIGITS] * 5)] * 5,
    "\n".join([" ".join(["1" * 5000] * 5)] * 5), [[None] * 5] * 5,
])
def test_parse_body_refuses_huge_and_odd_cells_with_a_reason(value) -> None:
    body, why = parse_body(value, 5)
    assert body is None and why and len(why) < 300


def test_a_huge_voxel_in_propose_is_one_rejected_slot() -> None:
    """The case of issue 21: the other slot's body is kept."""
    bad = {**_design(0), "body": [[10**30, *row[1:]] for row in CHILD]}
    res = parse_propose(json.dumps({"designs": [bad, _design(1)]}), 2, 5, KNOWN)
    assert res.failed_slots == [0] and [d.slot_index for d in res.designs] == [1]
    assert "small integers" in res.rejected[0]
