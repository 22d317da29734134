"""Text rules for the skill library: what L1/L2 text may say, and how names are spelt.

Skills must describe morphology-level relations, never absolute positions (paper §3.3: "support a
central actuator column with a rigid side frame" transfers across grid sizes; "set cell (4,2) to
rigid" does not).  :func:`rule_text_violations` therefore forbids exact voxel coordinates, numeric
row/column indices and whole-body matrix templates, while relative regions ("lower-right corner",
"leftmost column"), counts and proportions ("4 H_ACT", "30% RIGID", "at least 2 anchors") and
shape language ("U-shape opening upward") stay allowed.
"""

from __future__ import annotations

import re

SKILL_ID_MAX_WORDS = 3
CLAIM_MAX_WORDS = 4
GROUP_LABEL_MAX_WORDS = 3
CONDITION_MIN_WORDS = 10
CONDITION_MAX_WORDS = 25

_SNAKE = re.compile(r"^[a-z][a-z0-9]*(?:_[a-z0-9]+)*$")
_VERSION_TOKEN = re.compile(r"^(?:v|ver|version|rev)?\d+$")
_STRUCTURE_WORD = re.compile(r"^[a-z][a-z0-9-]*$")

# ----- forbidden text patterns ----------------------------------------------------------------
_NUM = r"\d+"
_COORD_PATTERNS: tuple[re.Pattern[str], ...] = (
    # "(5,4)", "( 5 , 4 )"
    re.compile(rf"\(\s*{_NUM}\s*[,;]\s*{_NUM}\s*\)"),
    # "[1, 2]" as a coordinate pair
    re.compile(rf"\[\s*{_NUM}\s*,\s*{_NUM}\s*\](?!\s*,?\s*\[)"),
    # "[1][2]"
    re.compile(rf"\[\s*{_NUM}\s*\]\s*\[\s*{_NUM}\s*\]"),
    # "voxel at 3,2", "cell 3, 2", "position (3,2)", "at 3,2"
    re.compile(
        rf"\b(?:voxels?|cells?|positions?|pos|coordinates?|coords?|locations?|at)\s*"
        rf"(?:at\s*)?[\(\[]?\s*{_NUM}\s*[,;]\s*{_NUM}\b",
        re.IGNORECASE,
    ),
    # "x=3", "y = 2"
    re.compile(rf"\b[xy]\s*=\s*{_NUM}\b", re.IGNORECASE),
)
_INDEX_PATTERNS: tuple[re.Pattern[str], ...] = (
    # "row 0", "column 4", "col 3", "rows 2-3", "row #2", "column index 4", "row no. 1"
    re.compile(
        rf"\b(?:rows?|columns?|cols?)\s*(?:#|no\.?|number|index|idx)?\s*{_NUM}\b",
        re.IGNORECASE,
    ),
    # "2nd row", "4th column"
    re.compile(rf"\b{_NUM}(?:st|nd|rd|th)\s+(?:rows?|columns?|cols?)\b", re.IGNORECASE),
    # "r3c4", "R0C2"
    re.compile(rf"\br{_NUM}\s*c{_NUM}\b", re.IGNORECASE),
)
# "[[0, 1, 3], ...": a nested list of integers
_NESTED_INT_LIST = re.compile(r"\[\s*\[\s*-?\d+(?:\s*,\s*-?\d+)*\s*\]")
# a flat list of at least five integers, e.g. one row of a body template
_LONG_INT_LIST = re.compile(r"\[\s*-?\d+(?:\s*,\s*-?\d+){4,}\s*\]")
# "01100/03300/..." digit strings chained by separators
_CHAINED_ROWS = re.compile(r"\b[0-5]{3,}(?:\s*[/;|]\s*[0-5]{3,})+\b")
# a whole nested integer matrix, removed before the coordinate checks so it is reported once
_MATRIX_SPAN = re.compile(r"\[\s*\[[\d\s,\[\]-]*\]\s*\]")
# one line of a grid: at least three single voxel digits separated by spaces or commas
_GRID_LINE = re.compile(r"^\s*[\[\(]?\s*[0-5](?:\s*[, ]\s*[0-5]){2,}\s*[\]\)]?\s*,?\s*$")


def _snippet(match: re.Match[str]) -> str:
    return match.group(0).strip()


def rule_text_violations(text: str) -> list[str]:
    """Reasons ``text`` is not allowed as skill text (empty list when it is fine).

    Forbidden: exact voxel coordinates ("(5,4)", "voxel at 3,2", "cell [1][2]"), numeric row or
    column indices ("row 0", "column 4", "col 3", "rows 2-3", "r3c4"), and full-body matrix templates
    (nested integer lists or multi-line digit grids).  Underscores count as spaces, so snake_case
    claims such as ``row_0_rigid`` are caught too.
    """
    if not isinstance(text, str):
        return [f"rule text must be a string, got {type(text).__name__}"]
    out: list[str] = []
    spaced = _MATRIX_SPAN.sub(" ", text).replace("_", " ")
    for pat in _COORD_PATTERNS:
        m = pat.search(spaced)
        if m:
            out.append(
                f"exact voxel coordinates are not allowed ({_snippet(m)!r}); "
                "describe a relative region instead"
            )
            break
    for pat in _INDEX_PATTERNS:
        m = pat.search(spaced)
        if m:
            out.append(
                f"numeric row/column indices are not allowed ({_snippet(m)!r}); use relative terms such as "
                "'top row' or 'leftmost column'"
            )
            break
    m = _NESTED_INT_LIST.search(text) or _LONG_INT_LIST.search(text) or _CHAINED_ROWS.search(text)
    grid_lines = sum(1 for ln in text.splitlines() if _GRID_LINE.match(ln))
    if m or grid_lines >= 2:
        what = repr(_snippet(m)[:40]) if m else f"{grid_lines} grid lines"
        out.append(f"full-body matrix templates are not allowed ({what}); describe the structure in words")
    return out


# ----- names and sizes ------------------------------------------------------------------------
def word_count(text: str) -> int:
    """Number of whitespace-separated words (a hyphenated word counts once)."""
    return len(text.split())


def snake_case_violations(name: object, max_words: int, what: str, min_words: int = 1) -> list[str]:
    """Reasons ``name`` is not a snake_case identifier of ``min_words``..``max_words`` words."""
    if not isinstance(name, str) or not name:
        return [f"{what} must be a non-empty string, got {name!r}"]
    if not _SNAKE.match(name):
        return [f"{what} {name!r} is not snake_case (lower-case words joined by '_')"]
    n = len(name.split("_"))
    if n > max_words or n < min_words:
        span = f"{min_words}-{max_words}" if min_words > 1 else f"at most {max_words}"
        return [f"{what} {name!r} has {n} words; expected {span}"]
    return []


def skill_id_violations(skill_id: object) -> list[str]:
    """Reasons ``skill_id`` is not a valid skill id: snake_case, at most 3 words, no version suffix."""
    out = snake_case_violations(skill_id, SKILL_ID_MAX_WORDS, "skill_id")
    if out:
        return out
    assert isinstance(skill_id, str)
    last = skill_id.split("_")[-1]
    if len(skill_id.split("_")) > 1 and _VERSION_TOKEN.match(last):
        out.append(f"skill_id {skill_id!r} ends in a version suffix {last!r}; name the structure instead")
    return out


def claim_violations(claim: object) -> list[str]:
    """Reasons ``claim`` is not a valid L2 claim: snake_case, 1-4 words, no coordinates or indices."""
    out = snake_case_violations(claim, CLAIM_MAX_WORDS, "claim")
    if not out:
        out += rule_text_violations(str(claim))
    return out


def group_label_violations(label: object) -> list[str]:
    """Reasons a merge ``group_label`` is invalid: snake_case, at most 3 words."""
    return snake_case_violations(label, GROUP_LABEL_MAX_WORDS, "group_label")


def condition_violations(
    condition: object, lo: int = CONDITION_MIN_WORDS, hi: int = CONDITION_MAX_WORDS, length: bool = True
) -> list[str]:
    """Reasons an L1 condition is invalid: ``lo``..``hi`` words and no coordinates/indices/templates.

    ``length=False`` leaves the word count out (it is then a warning: :func:`condition_length_warning`).
    """
    if not isinstance(condition, str) or not condition.strip():
        return [f"L1 condition must be a non-empty string, got {condition!r}"]
    out: list[str] = []
    if length:
        warning = condition_length_warning(condition, lo, hi)
        if warning:
            out.append(warning)
    out += rule_text_violations(condition)
    return out


def condition_length_warning(condition: str, lo: int = CONDITION_MIN_WORDS, hi: int = CONDITION_MAX_WORDS) -> str:
    """A warning when an L1 condition is outside ``lo``..``hi`` words ("" when it is inside)."""
    n = word_count(condition)
    return "" if lo <= n <= hi else f"L1 condition has {n} words; expected {lo}-{hi}"


def structure_violations(structure: object) -> list[str]:
    """Reasons an L1 ``structure`` is invalid: exactly one coarse lower-case word (hyphens allowed)."""
    if not isinstance(structure, str) or not structure.strip():
        return [f"L1 structure must be a non-empty word, got {structure!r}"]
    if not _STRUCTURE_WORD.match(structure.strip()):
        return [f"L1 structure {structure!r} must be one lower-case word (e.g. 'frame', 'tripod')"]
    return []


def normalise_name(text: str) -> str:
    """snake_case of ``text``: CamelCase split, words joined with '_', lower-cased.

    "Rigid Side-Frame" → "rigid_side_frame", "RigidSideFrame" → "rigid_side_frame",
    "rigid.side/frame" → "rigid_side_frame".
    """
    s = re.sub(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", "_", text.strip())
    return "_".join(w for w in re.split(r"[^A-Za-z0-9]+", s) if w).lower()
