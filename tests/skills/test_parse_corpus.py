"""The parse corpus (issue 12, item 6): every answer parses to what it means, or is refused."""

from __future__ import annotations

import pytest
from parse_corpus import check, load_corpus, rates

ENTRIES = load_corpus()


def test_corpus_covers_the_shapes_hosted_models_produce() -> None:
    assert len(ENTRIES) >= 60
    shapes = {e["shape"] for e in ENTRIES}
    assert {"well-formed", "chatty", "fenced", "truncated", "wrong-keys", "wrong-shape", "mixed"} <= shapes
    assert {e["op"] for e in ENTRIES} == {"propose", "propose_init", "attribute", "add", "diagnose", "merge"}
    assert {e["kind"] for e in ENTRIES} == {"accept", "refuse"}
    assert len({e["id"] for e in ENTRIES}) == len(ENTRIES)


@pytest.mark.parametrize("entry", ENTRIES, ids=[e["id"] for e in ENTRIES])
def test_corpus_entry(entry) -> None:
    ok, why = check(entry)
    assert ok, why


def test_rates_count_failures() -> None:
    broken = [dict(ENTRIES[0], expect={"parse_error": True})]
    r = rates(broken)
    assert r["accept"]["passed"] == 0 and r["accept"]["share"] == 0.0 and r["refuse"]["share"] is None
