"""The Body constructor is total (issue 21): any input is a Body or a BodyFormatError, never another error."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from autorobotist.design.body import MAX_NPZ_ARRAY_BYTES, Body, BodyFormatError

GOOD = [[1, 1, 1], [3, 0, 3], [4, 0, 4]]


def _deep(n: int) -> list:
    v: list = [1]
    for _ in range(n):
        v = [v]
    return v


HOSTILE_GRIDS = [
    [[10**30]], [[-(10**30)]], [[10**5000]], [[1e30]], [[-1e308]], [[float("nan")]], [[float("inf")]],
    [[1.5]], [["1"]], [["1" + "0" * 400]], [[b"1"]], [[None]], [[True, 1]], [[1 + 2j]], [[[1]]],
    [[1, 2], [3]], _deep(100), _deep(5000), [[2**63]], [[2**64]], [[-(2**63) - 1]], [[{"a": 1}]], 5, "abc",
    None, np.array([[10**30]], dtype=object), np.array([["a"]]), np.zeros((2, 2), dtype=bool),
    np.full((2, 2), 1e30), np.full((2, 2), 200, dtype=np.int64), np.zeros((2, 2, 2)),
    np.array([[1 + 1j]]), np.array([[np.datetime64("2020-01-01")]]),
]


@pytest.mark.parametrize("grid", HOSTILE_GRIDS, ids=range(len(HOSTILE_GRIDS)))
def test_constructor_and_from_list_refuse_with_body_format_error(grid) -> None:
    for make in (Body, Body.from_list):
        with pytest.raises(BodyFormatError) as info:
            make(grid)
        assert len(str(info.value)) < 200  # a 5000-digit number is described, not printed


def test_legal_grids_are_unchanged() -> None:
    ref = Body(np.array(GOOD, dtype=np.int8))
    for same in (GOOD, [tuple(r) for r in GOOD], np.array(GOOD, dtype=object), np.array(GOOD, dtype=float),
                 np.array(GOOD, dtype=np.uint64), [[float(v) for v in r] for r in GOOD]):
        assert Body(same) == ref and Body(same).hash == ref.hash and Body(same).grid.dtype == np.int8
    assert Body([[-128, 127]]).to_list() == [[-128, 127]]  # the int8 range itself is representable
    with pytest.raises(BodyFormatError, match="small integers"):
        Body([[128]])


@pytest.mark.parametrize("text", [
    json.dumps({"body": [[10**30] * 3] * 3}), json.dumps({"body": [[1e30] * 3] * 3}),
    '{"body": [[' + "1" * 5000 + "]]}", "[" * 100_000 + "]" * 100_000, json.dumps({"body": [["1", "2"]]}),
    json.dumps({"body": [[[1, 2]]]}), json.dumps({"body": [[True, False]]}), '{"body": [[NaN]]}',
])
def test_json_body_files_refuse(tmp_path, text) -> None:
    p = tmp_path / "b.json"
    p.write_text(text)
    with pytest.raises(BodyFormatError):
        Body.load(p)


@pytest.mark.parametrize("text", ["1" * 5000 + " 1\n1 1", "1" + "0" * 30 + " 1\n1 1", "1e30 1\n1 1"])
def test_text_body_files_refuse(tmp_path, text) -> None:
    p = tmp_path / "b.txt"
    p.write_text(text)
    with pytest.raises(BodyFormatError):
        Body.load(p)


def _npz(path, **arrays) -> None:
    np.savez(path, **arrays)


@pytest.mark.parametrize("kind", ["big_float", "deep", "strings", "bools", "objects", "truncated", "not_zip",
                                  "zip_bomb", "no_arr0", "empty"])
def test_npz_body_files_refuse_naming_the_file(tmp_path, kind) -> None:
    p = tmp_path / "b.npz"
    if kind == "big_float":
        _npz(p, arr_0=np.full((5, 5), 1e30))
    elif kind == "deep":
        _npz(p, arr_0=np.ones((2, 2, 2, 2)))
    elif kind == "strings":
        _npz(p, arr_0=np.array([["1", "2"], ["3", "4"]]))
    elif kind == "bools":
        _npz(p, arr_0=np.ones((3, 3), dtype=bool))
    elif kind == "objects":  # would need pickle to load: never unpickled
        np.savez(p, arr_0=np.array([[10**30]], dtype=object))
    elif kind == "truncated":
        Body(GOOD).save_npz(p)
        p.write_bytes(p.read_bytes()[:-40])
    elif kind == "not_zip":
        p.write_bytes(b"PK\x03\x04" + b"\x00" * 100)
    elif kind == "zip_bomb":  # small on disk, huge unpacked
        np.savez_compressed(p, arr_0=np.zeros((MAX_NPZ_ARRAY_BYTES // 8 + 1,)))
        assert p.stat().st_size < 100_000
    elif kind == "no_arr0":
        _npz(p, other=np.ones((2, 2)))
    else:
        p.write_bytes(b"")
    with pytest.raises(BodyFormatError) as info:
        Body.load(p)
    assert str(p) in str(info.value)


def test_a_good_npz_still_loads(tmp_path) -> None:
    p = tmp_path / "b.npz"
    Body(GOOD).save_npz(p)
    assert Body.load(p) == Body(GOOD)
    with zipfile.ZipFile(p) as z:
        assert sorted(z.namelist()) == ["arr_0.npy", "arr_1.npy"]
