"""Refused-but-parsed Add answers are failed upkeep calls; a library that never formed flags the run."""

from autorobotist.report.fallback import fallback_share, upkeep_failures


def _add_record(error=None):
    return {"operation": "add", "error": error}


def test_an_add_that_asked_to_add_and_was_refused_is_a_failed_call():
    audit = [{"event": "no_add", "gen": 1, "requested_action": "add", "reasoning": {}},
             {"event": "no_add", "gen": 2, "requested_action": "no_add", "reasoning": {}}]
    out = upkeep_failures([_add_record(), _add_record()], audit)
    assert out["add"].calls == 2 and out["add"].failed == 1  # the model's own "no_add" is an answer, not a failure


def test_a_library_that_never_formed_is_flagged():
    audit = [{"event": "no_add", "gen": g, "requested_action": "add", "reasoning": {}} for g in range(5)]
    fb = fallback_share([], [_add_record() for _ in range(5)], audit)
    assert fb.library_never_formed and fb.flagged
    assert "LIBRARY NEVER FORMED: 0 skills from 5 Add decisions" in fb.line()
    assert fb.upkeep_line() == "upkeep calls failed: add 5/5 (5/5, 100.0%)"
    formed = fallback_share([], [_add_record()], [{"event": "add", "gen": 0, "skill_id": "s"}])
    assert not formed.library_never_formed and not formed.flagged
    assert not fallback_share([], [], []).library_never_formed  # no Add asked: nothing to say
