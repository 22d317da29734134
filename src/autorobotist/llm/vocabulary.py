"""The offline heuristic's vocabulary: structure words, the condition phrases and their descriptor
targets, the leaf changes Diagnose writes, and the wording of descriptor values.

:func:`text_targets` maps a text built from this vocabulary (or a keyword-bearing LLM text) back to
descriptor targets; no text here contains voxel coordinates or row/column indices.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

from autorobotist.llm.descriptors import CLEAR_CHANGE, DESCRIPTORS, SCALE


# ----- structure words and the phrase vocabulary ----------------------------------------------------
@dataclass(frozen=True)
class Structure:
    """A structure word: its descriptor targets and the base text of conditions built on it."""

    word: str
    targets: dict[str, float]
    base: str


STRUCTURES: dict[str, Structure] = {
    s.word: s
    for s in [
        Structure(
            "arch",
            {"feet": 2.0, "support": 0.5, "symmetry": 0.85},
            "arch standing on two separated feet with an open gap beneath the span",
        ),
        Structure(
            "bridge",
            {"feet": 2.0, "support": 0.45, "width": 1.0},
            "bridge whose wide deck rests on two separated feet",
        ),
        Structure(
            "tripod",
            {"feet": 3.0, "support": 0.6},
            "tripod standing on three separated feet below a connected top",
        ),
        Structure(
            "fork",
            {"feet": 2.0, "support": 0.4, "com_y": 0.35},
            "fork with a solid upper block splitting into two separated prongs below",
        ),
        Structure(
            "crawler",
            {"height": 0.6, "support": 0.9, "feet": 1.0},
            "crawler with a continuous flat underside kept in full ground contact",
        ),
        Structure(
            "beam",
            {"height": 0.45, "width": 1.0, "support": 0.9},
            "beam spanning the full width at low height with a continuous underside",
        ),
        Structure(
            "rail",
            {"height": 0.5, "width": 1.0, "h_share": 0.7},
            "rail of horizontally chained voxels spanning the full width",
        ),
        Structure(
            "column",
            {"width": 0.45, "height": 1.0},
            "column that is narrow and tall with stacked load-bearing voxels",
        ),
        Structure("frame", {"rigid_share": 0.3, "fill": 0.7}, "frame of rigid members wrapped around the actuators"),
        Structure(
            "shell",
            {"fill": 0.9, "rigid_share": 0.3},
            "shell filling nearly the whole grid with a rigid outer layer",
        ),
        Structure("wedge", {"taper": 0.45}, "wedge whose height changes steadily from one side to the other"),
        Structure(
            "tail",
            {"symmetry": 0.45, "com_x": 0.62},
            "main body with a thin trailing tail extending off one side",
        ),
    ]
}
_STRUCTURE_ALIASES = {
    "portal": "arch",
    "legs": "arch",
    "block": "shell",
    "blob": "shell",
    "pillar": "column",
    "tower": "column",
    "plank": "beam",
    "ramp": "wedge",
    "slab": "beam",
    "body": "crawler",
}


@dataclass(frozen=True)
class Phrase:
    """A vocabulary entry: canonical text (used when writing), a regex (used when reading) and targets."""

    key: str
    token: str
    """Single word used in skill ids."""
    text: str
    pattern: re.Pattern[str]
    targets: dict[str, float]

    @property
    def is_adjective(self) -> bool:
        """True for texts placed before the structure word; others are trailing clauses."""
        return not self.text.startswith(("with ", "on ", "driven "))


def _p(key: str, token: str, text: str, pattern: str, **targets: float) -> Phrase:
    return Phrase(key, token, text, re.compile(pattern, re.IGNORECASE), targets)


PHRASES: tuple[Phrase, ...] = (
    _p("symmetric", "symmetric", "left-right symmetric", r"(?<!a)symmetr|mirror", symmetry=0.9),
    _p("asymmetric", "lopsided", "deliberately lopsided", r"asymmetr|lopsided|uneven sides", symmetry=0.5),
    _p(
        "act_rich",
        "actuated",
        "actuator-rich",
        r"actuator[- ]rich|many actuators|heavily actuated|dense actuat",
        actuator_share=0.6,
    ),
    _p(
        "act_sparse",
        "passive",
        "sparsely actuated",
        r"sparse(ly)? actuat|few actuators|lightly actuated|mostly passive",
        actuator_share=0.25,
    ),
    _p(
        "v_act",
        "vertical",
        "driven mainly by vertical actuators",
        r"vertical[- ]actuat|vertically actuat|v_act|vertical actuators",
        h_share=0.2,
    ),
    _p(
        "h_act",
        "horizontal",
        "driven mainly by horizontal actuators",
        r"horizontal[- ]actuat|horizontally actuat|h_act|horizontal actuators",
        h_share=0.8,
    ),
    _p("rigid", "rigid", "rigid-braced", r"\brigid", rigid_share=0.35),
    _p("soft", "soft", "soft-bodied", r"\bsoft[- ]bodied|\bcompliant|mostly soft", soft_share=0.4),
    _p("low", "low", "low-profile", r"low[- ]profile|\bsquat|\blow height|\bflat\b", height=0.5),
    _p("tall", "tall", "tall", r"\btall|\bupright|full[- ]height", height=1.0),
    _p(
        "wide_base",
        "wide",
        "with a wide base",
        r"wide (base|footprint|stance)|broad base|full[- ]width base",
        support=0.9,
        width=0.9,
    ),
    _p("narrow", "narrow", "narrow", r"\bnarrow", width=0.45),
    _p(
        "two_feet",
        "biped",
        "on two separated feet",
        r"\b(two|2|twin|pair of) (separated )?(legs|feet|prongs)|bipedal",
        feet=2.0,
    ),
    _p("three_feet", "tripod", "on three separated feet", r"\b(three|3) (separated )?(legs|feet)", feet=3.0),
    _p(
        "lower_act",
        "legged",
        "with actuators concentrated in the lower half",
        r"actuat\w* (concentrated )?(in|at|near|along) the (lower|bottom)|actuator-rich (lower|bottom|legs)",
        lower_actuation=0.8,
    ),
    _p(
        "upper_act",
        "topdrive",
        "with actuators concentrated in the upper half",
        r"actuat\w* (concentrated )?(in|at|near|along) the (upper|top)",
        lower_actuation=0.2,
    ),
    _p("dense", "dense", "densely filled", r"dense(ly)? fill|\bsolid\b|\bcompact", fill=0.9),
    _p("hollow", "hollow", "with a hollow open interior", r"hollow|open (interior|centre|center)", fill=0.55),
    _p(
        "right_mass",
        "forward",
        "with mass shifted toward the right side",
        r"(mass|weight) (shifted |biased )?(toward|to) the right|right-heavy",
        com_x=0.65,
    ),
    _p(
        "left_mass",
        "rearward",
        "with mass shifted toward the left side",
        r"(mass|weight) (shifted |biased )?(toward|to) the left|left-heavy",
        com_x=0.35,
    ),
    _p("bottom_heavy", "grounded", "bottom-heavy", r"bottom[- ]heavy|low cent(re|er) of mass", com_y=0.7),
    _p("top_heavy", "topheavy", "top-heavy", r"top[- ]heavy|high cent(re|er) of mass", com_y=0.35),
)
_PHRASE_BY_KEY = {p.key: p for p in PHRASES}


def structure_word(*texts: str | None) -> str | None:
    """The first known structure word (or alias) found in ``texts``, else None."""
    for text in texts:
        if not text:
            continue
        for tok in re.findall(r"[a-z]+", text.lower()):
            if tok in STRUCTURES:
                return tok
            if tok.rstrip("s") in STRUCTURES:
                return tok.rstrip("s")
            if tok in _STRUCTURE_ALIASES:
                return _STRUCTURE_ALIASES[tok]
    return None


def text_targets(text: str | None, structure: str | None = None) -> dict[str, float]:
    """Descriptor targets named by a skill / leaf text: the structure word's, then the phrases'."""
    out: dict[str, float] = {}
    word = structure_word(structure, text)
    if word:
        out.update(STRUCTURES[word].targets)
    for ph in PHRASES:
        if text and ph.pattern.search(text):
            out.update(ph.targets)
    return out


def target_distance(
    d: Mapping[str, float], targets: Mapping[str, float], weights: Mapping[str, float] | None = None
) -> float:
    """Weighted mean scaled absolute deviation of descriptors ``d`` from ``targets`` (0 = on target)."""
    if not targets:
        return 0.0
    num = den = 0.0
    for k, t in targets.items():
        w = 1.0 if weights is None else weights.get(k, 1.0)
        num += w * abs(d[k] - t) / SCALE[k]
        den += w
    return num / den if den else 0.0


# ----- leaf changes (what diagnose writes, what propose reads back) ---------------------------------
#: (descriptor, direction) → (claim, change phrase).
CHANGES: dict[tuple[str, int], tuple[str, str]] = {
    ("actuator_share", 1): ("more_actuators", "converting passive voxels to actuators"),
    ("actuator_share", -1): ("fewer_actuators", "replacing actuators with passive material"),
    ("h_share", 1): ("more_horizontal_actuation", "shifting the actuator mix toward horizontal actuators"),
    ("h_share", -1): ("more_vertical_actuation", "shifting the actuator mix toward vertical actuators"),
    ("rigid_share", 1): ("added_rigid_bracing", "adding rigid bracing"),
    ("rigid_share", -1): ("less_rigid_mass", "removing or softening rigid voxels"),
    ("soft_share", 1): ("softer_body", "adding soft passive material"),
    ("soft_share", -1): ("less_soft_mass", "removing soft passive material"),
    ("symmetry", 1): ("restored_symmetry", "making the two sides mirror each other more closely"),
    ("symmetry", -1): ("broken_symmetry", "making the two sides differ"),
    ("support", 1): ("wider_ground_contact", "widening the ground contact under the body"),
    ("support", -1): ("narrower_ground_contact", "opening gaps in the ground contact"),
    ("feet", 1): ("extra_foot", "splitting the ground contact into more separate feet"),
    ("feet", -1): ("merged_feet", "merging separate feet into fewer contacts"),
    ("height", 1): ("taller_body", "raising the body"),
    ("height", -1): ("lower_profile", "lowering the body profile"),
    ("width", 1): ("wider_body", "widening the body"),
    ("width", -1): ("narrower_body", "narrowing the body"),
    ("fill", 1): ("filled_gaps", "filling empty gaps inside the body"),
    ("fill", -1): ("hollowed_body", "hollowing out the body"),
    ("lower_actuation", 1): ("lower_half_actuation", "moving actuation into the lower half"),
    ("lower_actuation", -1): ("upper_half_actuation", "moving actuation into the upper half"),
    ("com_x", 1): ("mass_shift_right", "shifting mass toward the right side"),
    ("com_x", -1): ("mass_shift_left", "shifting mass toward the left side"),
    ("com_y", 1): ("lower_centre_of_mass", "moving mass toward the bottom"),
    ("com_y", -1): ("higher_centre_of_mass", "moving mass toward the top"),
    ("taper", 1): ("stronger_taper", "making one side taller than the other"),
    ("taper", -1): ("evened_profile", "evening out the height of the two sides"),
}
CHANGE_BY_CLAIM = {claim: key for key, (claim, _) in CHANGES.items()}
#: Step a leaf-directed proposal tries to move its descriptor by.
LEAF_STEP = {d: 2.0 * CLEAR_CHANGE[d] for d in DESCRIPTORS} | {"feet": 1.0}

SNAKE_CASE = re.compile(r"^[a-z][a-z0-9]*(_[a-z0-9]+)*$")


_NAMES = {
    "fill": "fill ratio",
    "actuator_share": "actuator share",
    "h_share": "horizontal share of actuators",
    "rigid_share": "rigid share",
    "soft_share": "soft share",
    "symmetry": "left-right symmetry",
    "support": "ground contact across the base",
    "feet": "number of separate feet",
    "height": "relative height",
    "width": "relative width",
    "com_x": "horizontal mass centre (0 left, 1 right)",
    "com_y": "vertical mass centre (0 top, 1 bottom)",
    "lower_actuation": "share of actuators in the lower half",
    "taper": "height difference between the two sides",
}
_PERCENT = {"fill", "actuator_share", "h_share", "rigid_share", "soft_share", "support", "lower_actuation"}


def value_word(desc: str, value: float) -> str:
    if desc == "feet":
        return str(round(value))
    if desc in _PERCENT:
        return f"{round(100 * value)}%"
    return f"{value:.2f}"


def value_phrase(desc: str, value: float) -> str:
    """Coordinate-free wording of one descriptor value, e.g. 'actuator share of approximately 40%'."""
    return f"{_NAMES[desc]} of approximately {value_word(desc, value)}"


def change_phrase(desc: str, before: float, after: float) -> str:
    return f"{_NAMES[desc]} from {value_word(desc, before)} to {value_word(desc, after)}"
