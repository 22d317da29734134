import numpy as np
import pytest

from autorobotist.design import Body, InvalidBodyError, check, is_valid, repair, require_valid
from autorobotist.design.samples import sample


def codes(body, size=None):
    return [v.code for v in check(body, size)]


def test_valid_samples():
    for name in ("biped", "block", "crawler", "tripod"):
        assert is_valid(sample(name), 5)


def test_named_violations():
    assert codes(Body(np.full((4, 5), 3))) == ["wrong_shape"]
    assert codes(sample("block"), 10) == ["wrong_shape"]
    assert codes(Body(np.zeros((3, 3)))) == ["empty_body"]
    assert codes(Body.from_text("H.H\n...\n...")) == ["disconnected"]
    assert codes(Body.from_text("RR\nSS")) == ["no_actuator"]
    g = sample("block").grid.copy()
    g[0, 0] = 5
    assert codes(Body(g)) == ["fixed_voxel"]
    g[0, 1] = 7
    g[0, 2] = -1
    v = check(Body(g))
    assert [x.code for x in v] == ["fixed_voxel", "illegal_value"]
    assert "[-1, 7]" in v[1].message


def test_require_valid_lists_everything():
    with pytest.raises(InvalidBodyError) as e:
        require_valid(Body.from_text("R.R\n...\n..."), 3)
    assert {v.code for v in e.value.violations} == {"disconnected", "no_actuator"}
    assert "disconnected" in str(e.value)


def test_repair_single_stray_voxel():
    b = Body.from_text("HHH.S\nVVV..\n.....\n.....\n.....")
    r = repair(b, 5)
    assert r.ok and is_valid(r.body, 5)
    assert r.body.diff(b) == [(0, 4, 0, 2)]
    assert "stray" in r.actions[0]


def test_repair_fixed_and_out_of_range():
    g = sample("block").grid.copy()
    g[2, 2] = 5
    g[0, 0] = 9
    r = repair(Body(g), 5)
    assert r.ok
    assert r.body.grid[2, 2] == 2 and r.body.grid[0, 0] == 2
    assert len(r.actions) == 2


def test_repair_missing_actuator_only_when_obvious():
    r = repair(Body.from_text("RRR\nRSR\nRRR"), 3)
    assert r.ok and r.body.grid[1, 1] == 4
    r2 = repair(Body.from_text("RSR\nRSR\nRRR"), 3)
    assert not r2.ok and "ambiguous" in r2.reason


def test_repair_refuses_ambiguous_and_shape():
    r = repair(Body.from_text("HH.VV\nHH.VV\n.....\n.....\n....."), 5)
    assert not r.ok and "disconnected" in r.reason
    r = repair(Body(np.full((4, 5), 3)), 5)
    assert not r.ok and "wrong shape" in r.reason


def test_repair_is_local_a_fixed_heavy_body_is_refused():
    """Issue 17: at most MAX_REPAIR_CELLS (2) cells change; 10 FIXED cells are not a local fix."""
    from autorobotist.design.validity import MAX_REPAIR_CELLS

    g = sample("block").grid.copy()
    cells = [tuple(c) for c in np.argwhere(g > 0)][:10]
    for r, c in cells:
        g[r, c] = 5
    r = repair(Body(g), 5)
    assert not r.ok and "10 cells hold FIXED" in r.reason and "not a local fix" in r.reason
    g2 = sample("block").grid.copy()
    g2[tuple(cells[0])] = 5
    assert repair(Body(g2), 5).ok and MAX_REPAIR_CELLS == 2
    g3 = sample("block").grid.copy()
    for r_, c_ in cells[:3]:
        g3[r_, c_] = 7
    assert not repair(Body(g3), 5).ok
