"""The robot body: an n×n grid of voxel types with a stable content hash and file round-trips.

Voxel types follow EvoGym: 0 empty, 1 rigid, 2 soft, 3 horizontal actuator, 4 vertical actuator.
Type 5 (FIXED) exists only in environment geometry and is never a legal body voxel.
"""

from __future__ import annotations

import hashlib
import json
import math
import zipfile
import zlib
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

import numpy as np


class Voxel(IntEnum):
    """EvoGym voxel types."""

    EMPTY = 0
    RIGID = 1
    SOFT = 2
    H_ACT = 3
    V_ACT = 4
    FIXED = 5


BODY_VOXELS = (Voxel.EMPTY, Voxel.RIGID, Voxel.SOFT, Voxel.H_ACT, Voxel.V_ACT)
ACTUATORS = (Voxel.H_ACT, Voxel.V_ACT)
_GLYPHS = {0: ".", 1: "R", 2: "S", 3: "H", 4: "V", 5: "F"}
_FROM_GLYPH = {g: v for v, g in _GLYPHS.items()}
#: Largest body file read (a 100x100 grid as JSON is ~30 kB).
MAX_BODY_FILE_BYTES = 1_000_000
#: Largest ``arr_0`` an ``.npz`` body file may unpack to (a 100x100 float64 grid is 80 kB).
MAX_NPZ_ARRAY_BYTES = 8_000_000


class BodyFormatError(ValueError):
    """A body file or text could not be parsed into a grid."""


#: The range of values a grid may hold (it is stored as int8; legal bodies use 0..4).
_CELL_RANGE = (-128, 127)


def _cell_text(v: object) -> str:
    """A short description of one grid entry for an error message (never a 4,300-digit number)."""
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        n = int(v)
        return str(n) if n.bit_length() <= 64 else f"an integer of {n.bit_length()} bits"
    if isinstance(v, (float, np.floating)):
        return f"{float(v):g}"
    return f"a {type(v).__name__}"


def _range_error(lo: object, hi: object) -> BodyFormatError:
    return BodyFormatError(f"voxel values must be small integers (0..4 are legal), got range "
                           f"[{_cell_text(lo)}, {_cell_text(hi)}]")


def _object_cells(arr: np.ndarray) -> np.ndarray:
    """An object array's entries as int64: each must be a finite integral number in ``_CELL_RANGE``."""
    cells = arr.ravel().tolist()
    for v in cells:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise BodyFormatError(f"body entries must be integers, got {_cell_text(v)}")
        if isinstance(v, (float, np.floating)) and not (math.isfinite(v) and float(v).is_integer()):
            raise BodyFormatError(f"a body grid must hold integers, got {_cell_text(v)}")
    ints = [int(v) for v in cells]
    if ints and (min(ints) < _CELL_RANGE[0] or max(ints) > _CELL_RANGE[1]):
        raise _range_error(min(ints), max(ints))
    return np.array(ints, dtype=np.int64).reshape(arr.shape)


def _grid_array(value: object) -> np.ndarray:
    """``value`` as a 2-D int8 array; any other input is a :class:`BodyFormatError`, never another error.

    Refused: anything that is not a rectangular 2-D grid (ragged, nested deeper, a scalar), entries
    that are not numbers (strings, bools, None, complex), non-finite or non-integral floats, and values
    outside [-128, 127], however large (``10**30``, ``1e308``, a 2**64 that numpy would hold as uint64).
    """
    try:  # Python rows are read cell by cell (numpy would turn [True, 1] into ints, [10**30] into objects)
        arr = np.asarray(value, dtype=object) if isinstance(value, (list, tuple)) else np.asarray(value)
    except (ValueError, TypeError, OverflowError, RecursionError) as exc:
        raise BodyFormatError(f"a body must be a rectangular 2-D grid of integers ({type(exc).__name__} "
                              "reading it)") from None
    if arr.ndim != 2:
        got = f"shape {arr.shape}" if arr.ndim <= 4 else f"{arr.ndim} dimensions"
        raise BodyFormatError(f"a body must be a 2-D grid, got an array of {got}")
    kind = arr.dtype.kind
    if kind == "O":
        return _object_cells(arr).astype(np.int8)
    if kind not in "iuf":
        what = {"b": "bool", "U": "str", "S": "bytes", "c": "complex"}.get(kind, str(arr.dtype))
        raise BodyFormatError(f"body entries must be integers, got {what} values")
    if not arr.size:
        return arr.astype(np.int8)
    if kind == "f":
        if not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
            raise BodyFormatError("a body grid must hold integers")
        lo, hi = float(arr.min()), float(arr.max())
    else:
        lo, hi = int(arr.min()), int(arr.max())
    if lo < _CELL_RANGE[0] or hi > _CELL_RANGE[1]:
        raise _range_error(lo, hi)
    return arr.astype(np.int8)


@dataclass(frozen=True, eq=False)
class Body:
    """An immutable n×n voxel grid.

    ``grid`` is an ``(n, n)`` int8 array, rows top-to-bottom and columns left-to-right (EvoGym's
    convention).  The grid may hold illegal values; :func:`autorobotist.design.validity.check`
    says which.  Equality and hashing are by content.
    """

    grid: np.ndarray

    def __post_init__(self) -> None:
        arr = _grid_array(self.grid)
        arr.setflags(write=False)
        object.__setattr__(self, "grid", arr)

    # ----- identity -------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.grid.shape  # type: ignore[return-value]

    @property
    def size(self) -> int:
        """Side length n of a square grid (rows for a non-square one)."""
        return int(self.grid.shape[0])

    @property
    def hash(self) -> str:
        """Stable content hash: sha256 of shape and row-major int8 values, first 16 hex digits."""
        h = hashlib.sha256()
        h.update(f"{self.grid.shape[0]}x{self.grid.shape[1]}:".encode())
        h.update(self.grid.astype(np.int8).tobytes(order="C"))
        return h.hexdigest()[:16]

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Body) and self.grid.shape == other.grid.shape and bool(
            np.array_equal(self.grid, other.grid)
        )

    def __hash__(self) -> int:
        return hash(self.hash)

    def __repr__(self) -> str:
        return f"Body({self.shape[0]}x{self.shape[1]}, hash={self.hash})"

    # ----- derived --------------------------------------------------------------------------
    def counts(self) -> dict[str, int]:
        """Number of voxels of each type, keyed by lower-case type name."""
        return {v.name.lower(): int(np.sum(self.grid == v)) for v in Voxel}

    @property
    def n_actuators(self) -> int:
        return int(np.isin(self.grid, ACTUATORS).sum())

    def diff(self, other: Body) -> list[tuple[int, int, int, int]]:
        """Cells that differ: ``(row, col, self_value, other_value)``; shapes must match."""
        if self.shape != other.shape:
            raise ValueError(f"cannot diff bodies of shapes {self.shape} and {other.shape}")
        rows, cols = np.nonzero(self.grid != other.grid)
        return [(int(r), int(c), int(self.grid[r, c]), int(other.grid[r, c])) for r, c in zip(rows, cols, strict=True)]

    def connections(self) -> np.ndarray:
        """EvoGym connections: ``(2, m)`` int array of flat-index pairs of 4-adjacent non-empty voxels."""
        g = self.grid
        n_rows, n_cols = g.shape
        pairs: list[tuple[int, int]] = []
        for r in range(n_rows):
            for c in range(n_cols):
                if g[r, c] == 0:
                    continue
                idx = r * n_cols + c
                if c + 1 < n_cols and g[r, c + 1] != 0:
                    pairs.append((idx, idx + 1))
                if r + 1 < n_rows and g[r + 1, c] != 0:
                    pairs.append((idx, idx + n_cols))
        if not pairs:
            return np.zeros((2, 0), dtype=np.int64)
        return np.array(pairs, dtype=np.int64).T

    def with_cell(self, row: int, col: int, value: int) -> Body:
        g = self.grid.copy()
        g[row, col] = value
        return Body(g)

    # ----- serialisation --------------------------------------------------------------------
    def to_list(self) -> list[list[int]]:
        return self.grid.astype(int).tolist()

    def to_text(self) -> str:
        """One line per row, one glyph per voxel (``.`` empty, R, S, H, V; F for FIXED)."""
        return "\n".join("".join(_GLYPHS.get(int(v), "?") for v in row) for row in self.grid)

    def to_json(self) -> str:
        return json.dumps({"body": self.to_list()})

    @classmethod
    def from_list(cls, rows: object) -> Body:
        if not isinstance(rows, list) or not rows or not all(isinstance(r, list) for r in rows):
            raise BodyFormatError("a body must be a non-empty list of rows (a list of lists of integers)")
        lengths = {len(r) for r in rows}
        if len(lengths) != 1:
            raise BodyFormatError(f"body rows have different lengths: {sorted(lengths)}")
        for r in rows:
            for v in r:
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise BodyFormatError(f"body entries must be integers, got a {type(v).__name__}")
        return cls(np.array(rows))

    @classmethod
    def from_text(cls, text: str) -> Body:
        """Parse glyph text (``.RSHVF``) or whitespace-separated integers, one row per line."""
        lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
        if not lines:
            raise BodyFormatError("empty body text")
        rows: list[list[int]] = []
        for i, ln in enumerate(lines, 1):
            if all(ch in _FROM_GLYPH for ch in ln):
                rows.append([_FROM_GLYPH[ch] for ch in ln])
            else:
                try:
                    rows.append([int(tok) for tok in ln.replace(",", " ").split()])
                except ValueError as exc:
                    # the row itself is not echoed: a wrong file (an .env, a key file) must not reach the terminal
                    raise BodyFormatError(f"cannot parse body row {i} ({len(ln)} characters): use glyphs .RSHV "
                                          "or integers") from exc
        return cls.from_list(rows)

    @classmethod
    def from_json(cls, text: str) -> Body:
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            raise BodyFormatError(f"invalid JSON: {exc.msg} at line {exc.lineno}") from exc
        except (ValueError, RecursionError) as exc:  # an integer of over 4,300 digits; nesting too deep
            raise BodyFormatError(f"invalid JSON body ({type(exc).__name__}: {str(exc)[:120]})") from None
        if isinstance(obj, dict):
            if "body" not in obj:
                raise BodyFormatError("JSON object has no 'body' key")
            obj = obj["body"]
        return cls.from_list(obj)

    def save_npz(self, path: str | Path) -> None:
        """Save as EvoGym does: ``np.savez(path, body, connections)`` (keys arr_0, arr_1)."""
        np.savez(path, self.grid.astype(np.float64), self.connections().astype(np.float64))

    @classmethod
    def load_npz(cls, path: str | Path) -> Body:
        """Read ``arr_0`` of an EvoGym ``.npz``; any unreadable file (truncated, not a zip, pickled
        objects, an array that would decompress to more than :data:`MAX_NPZ_ARRAY_BYTES`, a grid that
        is not a body) is a :class:`BodyFormatError` naming the file."""
        try:
            with np.load(path, allow_pickle=False) as data:
                if "arr_0" not in data:
                    raise BodyFormatError(f"{path}: no arr_0 (body) array in the .npz file")
                size = data.zip.getinfo("arr_0.npy").file_size
                if size > MAX_NPZ_ARRAY_BYTES:
                    raise BodyFormatError(f"{path}: arr_0 would be {size:,} bytes unpacked, too large for a body "
                                          f"(limit {MAX_NPZ_ARRAY_BYTES:,})")
                grid = data["arr_0"]
        except BodyFormatError:
            raise
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
            raise BodyFormatError(f"{path}: not a readable .npz file ({type(exc).__name__}: "
                                  f"{str(exc)[:200]})") from None
        try:
            return cls(grid)
        except BodyFormatError as exc:
            raise BodyFormatError(f"{path}: {exc}") from None

    @classmethod
    def load(cls, path: str | Path) -> Body:
        """Load a body from ``.json``, ``.npz`` or a text grid file (chosen by extension)."""
        p = Path(path)
        if not p.exists():
            raise BodyFormatError(f"{p}: no such file")
        if not p.is_file():  # a folder, a named pipe, /dev/zero: reading would fail or never end
            raise BodyFormatError(f"{p}: not a regular file")
        size = p.stat().st_size
        if size > MAX_BODY_FILE_BYTES:
            raise BodyFormatError(f"{p}: {size:,} bytes is too large for a body file (limit {MAX_BODY_FILE_BYTES:,})")
        if p.suffix == ".npz":
            return cls.load_npz(p)
        try:
            text = p.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise BodyFormatError(f"{p}: not a text body file (not UTF-8); use .json, .npz or a text grid") from None
        if p.suffix == ".json":
            return cls.from_json(text)
        return cls.from_text(text)

    def save(self, path: str | Path) -> None:
        p = Path(path)
        if p.suffix == ".npz":
            self.save_npz(p)
        elif p.suffix == ".json":
            p.write_text(self.to_json() + "\n")
        else:
            p.write_text(self.to_text() + "\n")
