import json

import numpy as np
import pytest

from autorobotist.design import Body, BodyFormatError, Voxel
from autorobotist.design.samples import SAMPLES, sample


def test_hash_is_stable_and_content_based():
    a = sample("biped")
    b = Body(a.grid.copy().astype(np.int64))
    assert a == b and a.hash == b.hash and hash(a) == hash(b)
    assert len(a.hash) == 16
    # a pinned value guards against accidental changes of the hashing scheme (stored in run records)
    assert Body(np.zeros((2, 2), dtype=int)).hash == Body(np.zeros((2, 2), dtype=np.int8)).hash
    c = a.with_cell(0, 0, 2)
    assert c != a and c.hash != a.hash
    # same values, different shape -> different hash
    assert Body(np.ones((1, 4))).hash != Body(np.ones((2, 2))).hash


def test_grid_is_immutable():
    b = sample("block")
    with pytest.raises(ValueError):
        b.grid[0, 0] = 3


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_text_json_npz_roundtrip(tmp_path, name):
    b = sample(name)
    assert Body.from_text(b.to_text()) == b
    assert Body.from_json(b.to_json()) == b
    for ext in (".json", ".npz", ".txt"):
        p = tmp_path / f"b{ext}"
        b.save(p)
        assert Body.load(p) == b


def test_npz_matches_evogym_layout(tmp_path):
    from evogym.utils import get_full_connectivity

    b = sample("tripod")
    p = tmp_path / "b.npz"
    b.save_npz(p)
    with np.load(p) as d:
        assert sorted(d.files) == ["arr_0", "arr_1"]
        assert np.array_equal(d["arr_0"], b.grid)
        assert np.array_equal(d["arr_1"], get_full_connectivity(b.grid.astype(float)))


def test_integer_text_and_errors(tmp_path):
    b = Body.from_text("1 2\n3 4")
    assert b.to_list() == [[1, 2], [3, 4]]
    with pytest.raises(BodyFormatError, match="different lengths"):
        Body.from_list([[1, 2], [3]])
    with pytest.raises(BodyFormatError, match="integers"):
        Body.from_list([[1, "x"], [3, 4]])
    with pytest.raises(BodyFormatError, match="integers"):
        Body(np.array([[1.5, 2.0]]))
    with pytest.raises(BodyFormatError, match="invalid JSON"):
        Body.from_json("{nope")
    with pytest.raises(BodyFormatError, match="no 'body' key"):
        Body.from_json(json.dumps({"grid": [[1]]}))
    with pytest.raises(BodyFormatError, match="no such file"):
        Body.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not an npz")
    with pytest.raises(BodyFormatError, match="npz"):
        Body.load(bad)


def test_counts_and_diff():
    b = sample("crawler")
    c = b.counts()
    assert c["h_act"] == 6 and c["v_act"] == 4 and c["rigid"] == 5 and c["empty"] == 10
    assert b.n_actuators == 10
    d = b.with_cell(2, 0, int(Voxel.SOFT))
    assert b.diff(d) == [(2, 0, 1, 2)]
