"""The skill library's records and their arithmetic (paper §3.3-3.4): :class:`L1` archetypes,
:class:`Leaf` L2 rules, :class:`Observation` L3 evidence, the :class:`Skill` that holds them,
the skill weight of eq. 1 and weighted sampling, the outcomes of Diagnose and Merge, and the
library's JSON text format (:func:`json_text`).  :class:`autorobotist.skills.library.SkillLibrary`
applies the operations to them.
"""

from __future__ import annotations

import copy
import json
import math
import re
from collections.abc import Sequence
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

import numpy as np

from autorobotist.design.body import Body
from autorobotist.skills.rules import condition_violations, skill_id_violations, structure_violations

SCHEMA_VERSION = 1
DELTA_MAX = 2.0
"""Skill-weight saturation cap δ_max (Appendix B)."""
ATTEMPT_CAP = 3
"""Hard cap on no_leaf reconsiderations of one observation (Appendix A, Diagnose)."""
REATTRIBUTION_THRESHOLD = 30
"""Unassigned-pool re-attribution threshold (Appendix B)."""
POSITIVE = "positive"
NEGATIVE = "negative"
POLARITY_PREFIX = {POSITIVE: "pos", NEGATIVE: "neg"}
PATHS = ("A", "B", "init")
"""Proposal paths: A skill-conditioned LLM, B GA mutation, init cold-start population."""


class LibraryError(ValueError):
    """A library operation cannot be applied as asked."""


class SchemaVersionError(LibraryError):
    """A library file has no schema version, or one this code does not read."""


class LibraryFormatError(LibraryError):
    """A library file or dict does not follow the schema."""


class DuplicateSkillError(LibraryError):
    """A skill with this id already exists."""


class UnknownSkillError(LibraryError):
    """No skill with this id."""


# ----- (de)serialisation helpers --------------------------------------------------------------
def from_fields(cls: type, d: Any, where: str) -> dict[str, Any]:
    """Check ``d`` against the dataclass fields of ``cls``; returns a shallow copy of it."""
    if not isinstance(d, dict):
        raise LibraryFormatError(f"{where}: expected a JSON object, got {type(d).__name__}")
    names = {f.name for f in fields(cls)}
    required = {f.name for f in fields(cls) if f.default is MISSING and f.default_factory is MISSING}
    missing = sorted(required - d.keys())
    if missing:
        raise LibraryFormatError(f"{where}: missing field(s) {missing}")
    unknown = sorted(set(d) - names)
    if unknown:
        raise LibraryFormatError(f"{where}: unknown field(s) {unknown} (expected {sorted(names)})")
    return dict(d)


def opt_float(x: Any) -> float | None:
    return None if x is None else float(x)


def body_list(body: Body | Sequence[Sequence[int]] | np.ndarray | None) -> list[list[int]] | None:
    if body is None:
        return None
    if isinstance(body, Body):
        return body.to_list()
    return [[int(v) for v in row] for row in body]


def _is_scalar(x: Any) -> bool:
    return x is None or isinstance(x, (bool, int, float, str))


def json_text(obj: Any, indent: int = 2, width: int = 100, sort_keys: bool = True) -> str:
    """Diff-friendly JSON: ``indent`` spaces, short lists of scalars on one line, keys sorted.

    ``sort_keys=False`` keeps insertion order (used for prompts).  Body matrices therefore show one
    row per line.  The output is valid JSON (``json.loads``).
    """

    def dump(o: Any, level: int) -> str:
        pad, pad1 = " " * (indent * level), " " * (indent * (level + 1))
        if isinstance(o, dict):
            if not o:
                return "{}"
            items = [
                f"{pad1}{json.dumps(str(k))}: {dump(v, level + 1)}"
                for k, v in (sorted(o.items(), key=lambda kv: str(kv[0])) if sort_keys else o.items())
            ]
            return "{\n" + ",\n".join(items) + "\n" + pad + "}"
        if isinstance(o, (list, tuple)):
            if not o:
                return "[]"
            if all(_is_scalar(x) for x in o):
                inline = "[" + ", ".join(json.dumps(x) for x in o) + "]"
                if len(inline) + len(pad1) <= width:
                    return inline
            return "[\n" + ",\n".join(pad1 + dump(x, level + 1) for x in o) + "\n" + pad + "]"
        if isinstance(o, np.generic):
            return json.dumps(o.item())
        return json.dumps(o)

    return dump(obj, 0)


_SCALE_SUFFIX = re.compile(r"-\d+x\d+$")


def _claim_key(claim: str) -> str:
    """A claim compared case- and separator-insensitively ("Rigid-Side frame" = "rigid_side_frame")."""
    return "_".join(re.split(r"[\s\-_]+", claim.strip().lower())).strip("_")


def base_task(name: str) -> str:
    """Task name without a grid suffix: ``"Walker-v0-10x10"`` → ``"Walker-v0"``."""
    return _SCALE_SUFFIX.sub("", name)


# ----- records --------------------------------------------------------------------------------
CONTEST_SUPPORT = 5
"""A rule whose running mean gain has the sign against its polarity (ḡ < 0 for a positive rule, ḡ > 0 for a
negative one) with at least this support is *contested* (:attr:`Leaf.contested`)."""


@dataclass
class Leaf:
    """An L2 rule: a positive (tends to help) or negative (failure mode) structural sub-pattern."""

    leaf_id: str
    """``pos_<k>`` / ``neg_<k>``."""
    polarity: str
    """"positive" or "negative"."""
    claim: str
    """snake_case name of 1-4 words."""
    description: str
    """One structural sentence (relative regions, counts, shapes; no coordinates)."""
    support: int = 0
    """m_ℓ: number of supporting observations with a gain."""
    avg_gain: float = 0.0
    """ḡ_ℓ: running mean of the supporting gains (eq. 2)."""
    obs_ids: list[int] = field(default_factory=list)
    """Ids of all supporting observations (gainless ones included)."""
    created_gen: int = 0

    def add_evidence(self, obs_id: int, gain: float | None) -> bool:
        """Record one supporting observation; eq. 2: m ← m+1, ḡ ← ḡ + (g − ḡ)/m.

        Returns False (and changes nothing) when ``obs_id`` already supports this leaf.
        """
        if obs_id in self.obs_ids:
            return False
        self.obs_ids.append(int(obs_id))
        if gain is not None:
            self.support += 1
            self.avg_gain += (float(gain) - self.avg_gain) / self.support
        return True

    @property
    def contested(self) -> bool:
        """The evidence runs against the rule's polarity: ḡ < 0 for a positive rule (ḡ > 0 for a negative
        one) with support ≥ :data:`CONTEST_SUPPORT`.  Derived from the statistics, so it follows eq. 2 both
        ways; prompts list such a rule apart, never as an established rule of its polarity."""
        wrong = self.avg_gain < 0 if self.polarity == POSITIVE else self.avg_gain > 0
        return wrong and self.support >= CONTEST_SUPPORT

    def view(self, contested: bool = True) -> dict[str, Any]:
        """The leaf as the LLM contexts show it (docs/llm-operations.md); a contested rule carries
        ``"contested": true`` (``contested`` False: never, the rule is shown with its stated polarity)."""
        out = {
            "leaf_id": self.leaf_id,
            "polarity": self.polarity,
            "claim": self.claim,
            "description": self.description,
            "avg_gain": self.avg_gain,
            "support": self.support,
        }
        if contested and self.contested:
            out["contested"] = True
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "leaf_id": self.leaf_id,
            "polarity": self.polarity,
            "claim": self.claim,
            "description": self.description,
            "support": self.support,
            "avg_gain": self.avg_gain,
            "obs_ids": list(self.obs_ids),
            "created_gen": self.created_gen,
        }

    @classmethod
    def from_dict(cls, d: Any, where: str = "leaf") -> Leaf:
        d = from_fields(cls, d, where)
        if d["polarity"] not in POLARITY_PREFIX:
            raise LibraryFormatError(f"{where}: polarity {d['polarity']!r} is not positive/negative")
        return cls(
            leaf_id=str(d["leaf_id"]),
            polarity=d["polarity"],
            claim=str(d["claim"]),
            description=str(d["description"]),
            support=int(d.get("support", 0)),
            avg_gain=float(d.get("avg_gain", 0.0)),
            obs_ids=[int(o) for o in d.get("obs_ids", [])],
            created_gen=int(d.get("created_gen", 0)),
        )


@dataclass
class Observation:
    """An L3 record: one evaluated child with its parent, fitness, gain and attribution.

    Bodies are lists of rows (top-to-bottom) of voxel ints; ``parent_body`` is None for cold-start
    bodies.  ``gain`` = ``fitness − parent_fitness``, None when either is missing.
    """

    obs_id: int
    child_body: list[list[int]]
    parent_body: list[list[int]] | None
    task: str
    scale: int
    """Grid side n of the body."""
    fitness: float | None
    parent_fitness: float | None
    gain: float | None
    valid: bool = True
    proposed_skill: str | None = None
    """Skill the proposal was conditioned on (path A), else None."""
    intended_leaf: str | None = None
    """Leaf id the proposal tried to instantiate (ids as they were at proposal time)."""
    path: str = "A"
    """"A" (skill-conditioned LLM), "B" (GA mutation) or "init" (cold start)."""
    generation: int = 0
    eval_index: int | None = None
    """Position in the run's sequence of unique evaluations."""
    leaf_id: str | None = None
    """Leaf this observation was assigned to (None: rule-free)."""
    attempts: int = 0
    """no_leaf decisions received so far (at most :data:`ATTEMPT_CAP`)."""
    exhausted: bool = False
    """True once ``attempts`` reached the cap: stays rule-free and is not diagnosed again."""
    refused_credit: dict[str, str] | None = None
    """The proposal's own attribution where credit was refused (``{"skill": id, "leaf": id}``, either key
    optional): what the answer named, kept as L3 provenance although no rule is credited with it.  Written
    to the library file only when set."""

    @property
    def pending(self) -> bool:
        """Rule-free and still eligible for Diagnose."""
        return self.leaf_id is None and not self.exhausted

    def body(self) -> Body:
        return Body.from_list(self.child_body)

    def view(self) -> dict[str, Any]:
        """``{obs_id, body, parent_body, fitness, gain}`` as in the add/diagnose contexts."""
        return {
            "obs_id": self.obs_id,
            "body": self.child_body,
            "parent_body": self.parent_body,
            "fitness": self.fitness,
            "gain": self.gain,
        }

    def to_dict(self) -> dict[str, Any]:
        out = {f.name: copy.deepcopy(getattr(self, f.name)) for f in fields(self)}
        if out["refused_credit"] is None:
            del out["refused_credit"]
        return out

    @classmethod
    def from_dict(cls, d: Any, where: str = "observation") -> Observation:
        d = from_fields(cls, d, where)
        if d.get("path", "A") not in PATHS:
            raise LibraryFormatError(f"{where}: path {d['path']!r} is not one of {PATHS}")
        return cls(
            obs_id=int(d["obs_id"]),
            child_body=body_list(d["child_body"]) or [],
            parent_body=body_list(d["parent_body"]),
            task=str(d["task"]),
            scale=int(d["scale"]),
            fitness=opt_float(d["fitness"]),
            parent_fitness=opt_float(d["parent_fitness"]),
            gain=opt_float(d["gain"]),
            valid=bool(d.get("valid", True)),
            proposed_skill=d.get("proposed_skill"),
            intended_leaf=d.get("intended_leaf"),
            path=d.get("path", "A"),
            generation=int(d.get("generation", 0)),
            eval_index=None if d.get("eval_index") is None else int(d["eval_index"]),
            leaf_id=d.get("leaf_id"),
            attempts=int(d.get("attempts", 0)),
            exhausted=bool(d.get("exhausted", False)),
            refused_credit=_refused_credit(d.get("refused_credit"), where),
        )


def _refused_credit(value: Any, where: str) -> dict[str, str] | None:
    """A stored ``refused_credit``: None, or a mapping of ``skill`` / ``leaf`` to id strings."""
    if value is None:
        return None
    if (not isinstance(value, dict) or not value or set(value) - {"skill", "leaf"}
            or not all(isinstance(v, str) for v in value.values())):
        raise LibraryFormatError(f"{where}: refused_credit must map 'skill' / 'leaf' to ids, got {value!r}")
    return {k: str(v) for k, v in value.items()}


@dataclass
class L1:
    """The archetype: one coarse structure word and a 10-25 word applicability condition."""

    structure: str
    condition: str

    def to_dict(self) -> dict[str, str]:
        return {"structure": self.structure, "condition": self.condition}

    @classmethod
    def from_dict(cls, d: Any, where: str = "l1") -> L1:
        d = from_fields(cls, d, where)
        return cls(str(d["structure"]), str(d["condition"]))


def skill_weight(gains: Sequence[float | None], delta_max: float = DELTA_MAX) -> float:
    """Eq. 1: w = (1 + Σ clip(g/δ_max, 0, 1)) / (2 + n) over the gains that are not None."""
    gs = [float(g) for g in gains if g is not None]
    total = math.fsum(min(max(g / delta_max, 0.0), 1.0) for g in gs)  # fsum: the same on every Python
    return (1.0 + total) / (2.0 + len(gs))


@dataclass
class Skill:
    """One skill: L1 archetype, L2 leaves, L3 observations and provenance."""

    skill_id: str
    task_family: list[str]
    l1: L1
    positive: list[Leaf] = field(default_factory=list)
    negative: list[Leaf] = field(default_factory=list)
    observations: list[Observation] = field(default_factory=list)
    next_leaf_id: int = 0
    next_obs_id: int = 0
    """Observations ever attached (the paper's next_obs_id_counter; not an id source)."""
    imported: bool = False
    source: dict[str, Any] | None = None
    """Provenance of an imported skill (source skill id, scales, library, generation)."""
    created_gen: int = 0
    merged_from: list[str] = field(default_factory=list)
    """Ids of skills absorbed into this one by Merge."""
    inspired_obs_ids: list[int] = field(default_factory=list)
    """Observations the Add decision cited as exemplars (audit only; L3 starts empty)."""

    def __post_init__(self) -> None:
        problems = (
            skill_id_violations(self.skill_id)
            + structure_violations(self.l1.structure)
            + condition_violations(self.l1.condition, length=False)
        )
        if problems:
            raise LibraryFormatError(f"invalid skill {self.skill_id!r}: " + "; ".join(problems))

    # ----- leaves -----------------------------------------------------------------------------
    @property
    def leaves(self) -> list[Leaf]:
        return [*self.positive, *self.negative]

    def leaf(self, leaf_id: str) -> Leaf | None:
        return next((lf for lf in self.leaves if lf.leaf_id == leaf_id), None)

    def leaf_ids(self) -> set[str]:
        return {lf.leaf_id for lf in self.leaves}

    def new_leaf(self, polarity: str, claim: str, description: str, gen: int) -> Leaf:
        """Create an empty leaf with the next id from this skill's counter."""
        if polarity not in POLARITY_PREFIX:
            raise LibraryError(f"polarity must be 'positive' or 'negative', got {polarity!r}")
        leaf = Leaf(
            f"{POLARITY_PREFIX[polarity]}_{self.next_leaf_id}", polarity, claim, description, created_gen=gen
        )
        self.next_leaf_id += 1
        (self.positive if polarity == POSITIVE else self.negative).append(leaf)
        return leaf

    def contradictions(self) -> list[list[Leaf]]:
        """Groups of leaves that state the same claim with both polarities (a rule and its negation).

        :meth:`SkillLibrary.resolve_contradictions` folds such a group into one rule; a library written
        before that existed may still hold some, and the browsers flag them.
        """
        by_claim: dict[str, list[Leaf]] = {}
        for lf in self.leaves:
            by_claim.setdefault(_claim_key(lf.claim), []).append(lf)
        return [g for g in by_claim.values() if len({lf.polarity for lf in g}) == 2]

    def duplicates(self) -> list[list[Leaf]]:
        """Groups of two or more leaves that state the same claim with the same polarity (e.g. the copies of
        one rule that a Merge appends from each absorbed skill), oldest first within a group."""
        by_claim: dict[tuple[str, str], list[Leaf]] = {}
        for lf in self.leaves:
            by_claim.setdefault((lf.polarity, _claim_key(lf.claim)), []).append(lf)
        return [g for g in by_claim.values() if len(g) > 1]

    def top_positive_leaves(self, k: int = 2, contested: bool = True) -> list[Leaf]:
        """The ``k`` positive leaves with the highest avg_gain (then support, then id); contested ones excluded
        (``contested`` False: included)."""
        return sorted((lf for lf in self.positive if not (contested and lf.contested)),
                      key=lambda lf: (-lf.avg_gain, -lf.support, lf.leaf_id))[:k]

    # ----- observations -----------------------------------------------------------------------
    def observation(self, obs_id: int) -> Observation | None:
        return next((o for o in self.observations if o.obs_id == obs_id), None)

    def pending_observations(self) -> list[Observation]:
        """Rule-free, non-exhausted observations: the input of Diagnose."""
        return [o for o in self.observations if o.pending]

    @property
    def gains(self) -> list[float]:
        return [o.gain for o in self.observations if o.gain is not None]

    def weight(self, delta_max: float = DELTA_MAX) -> float:
        """Eq. 1 over this skill's observations with a gain (0.5 without evidence)."""
        return skill_weight(self.gains, delta_max)

    @property
    def scales(self) -> list[int]:
        """Grid sizes of this skill's evidence (L3 scales, plus the source scales of an import)."""
        out = {o.scale for o in self.observations}
        if self.source:
            out.update(int(s) for s in self.source.get("scales", []))
        return sorted(out)

    def evidence_key(self) -> tuple[int, int, int]:
        """(observations, total leaf support, leaves): how much evidence the skill holds."""
        return len(self.observations), sum(lf.support for lf in self.leaves), len(self.leaves)

    # ----- context views ----------------------------------------------------------------------
    def brief(self, top_k: int = 2, contested: bool = True) -> dict[str, Any]:
        """``{skill_id, l1, top_positive_leaves}`` as in the attribute/add contexts (``contested``: contested
        rules are left out of the top positive leaves)."""
        return {
            "skill_id": self.skill_id,
            "l1": self.l1.to_dict(),
            "top_positive_leaves": [lf.view(contested) for lf in self.top_positive_leaves(top_k, contested)],
        }

    def slot_view(self, slot_index: int, contested: bool = True) -> dict[str, Any]:
        """``{slot_index, skill_id, l1, leaves}`` as in the propose context (``contested``: contested rules
        are marked)."""
        return {
            "slot_index": slot_index,
            "skill_id": self.skill_id,
            "l1": self.l1.to_dict(),
            "leaves": [lf.view(contested) for lf in self.leaves],
        }

    def family_view(self) -> dict[str, Any]:
        """``{skill_id, task_family, l1}`` as in the merge context."""
        return {"skill_id": self.skill_id, "task_family": list(self.task_family), "l1": self.l1.to_dict()}

    # ----- serialisation ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "skill_id": self.skill_id,
            "task_family": list(self.task_family),
            "l1": self.l1.to_dict(),
            "positive": [lf.to_dict() for lf in self.positive],
            "negative": [lf.to_dict() for lf in self.negative],
            "observations": [o.to_dict() for o in self.observations],
            "next_leaf_id": self.next_leaf_id,
            "next_obs_id": self.next_obs_id,
            "imported": self.imported,
            "source": copy.deepcopy(self.source),
            "created_gen": self.created_gen,
            "merged_from": list(self.merged_from),
            "inspired_obs_ids": list(self.inspired_obs_ids),
        }

    @classmethod
    def from_dict(cls, d: Any, where: str = "skill") -> Skill:
        d = from_fields(cls, d, where)
        where = f"{where} {d['skill_id']!r}"
        skill = cls(
            skill_id=str(d["skill_id"]),
            task_family=[str(t) for t in d["task_family"]],
            l1=L1.from_dict(d["l1"], f"{where}.l1"),
            positive=[
                Leaf.from_dict(x, f"{where}.positive[{i}]") for i, x in enumerate(d.get("positive", []))
            ],
            negative=[
                Leaf.from_dict(x, f"{where}.negative[{i}]") for i, x in enumerate(d.get("negative", []))
            ],
            observations=[
                Observation.from_dict(x, f"{where}.observations[{i}]")
                for i, x in enumerate(d.get("observations", []))
            ],
            next_leaf_id=int(d.get("next_leaf_id", 0)),
            next_obs_id=int(d.get("next_obs_id", 0)),
            imported=bool(d.get("imported", False)),
            source=d.get("source"),
            created_gen=int(d.get("created_gen", 0)),
            merged_from=[str(s) for s in d.get("merged_from", [])],
            inspired_obs_ids=[int(o) for o in d.get("inspired_obs_ids", [])],
        )
        for lf in skill.positive:
            if lf.polarity != POSITIVE:
                raise LibraryFormatError(
                    f"{where}: leaf {lf.leaf_id} in 'positive' has polarity {lf.polarity}"
                )
        for lf in skill.negative:
            if lf.polarity != NEGATIVE:
                raise LibraryFormatError(
                    f"{where}: leaf {lf.leaf_id} in 'negative' has polarity {lf.polarity}"
                )
        return skill


def normalised_weights(skills: Sequence[Skill], delta_max: float = DELTA_MAX) -> np.ndarray:
    """Eq. 1 weights of ``skills`` normalised to sum 1: shape ``(len(skills),)``."""
    w = np.array([s.weight(delta_max) for s in skills], dtype=float)
    return w / w.sum() if len(w) else w


def sample_skills(
    skills: Sequence[Skill], rng: np.random.Generator, k: int, delta_max: float = DELTA_MAX
) -> list[Skill]:
    """Draw ``k`` skills with replacement (one per slot) with probabilities ∝ eq. 1 weights."""
    if k <= 0:
        return []
    if not skills:
        raise LibraryError("cannot sample skills from an empty list")
    idx = rng.choice(len(skills), size=k, replace=True, p=normalised_weights(skills, delta_max))
    return [skills[int(i)] for i in idx]


# ----- operation outcomes ---------------------------------------------------------------------
@dataclass
class DiagnosisOutcome:
    """What :meth:`SkillLibrary.apply_diagnosis` did."""

    skill_id: str
    matched: list[tuple[int, str]] = field(default_factory=list)
    """(obs_id, leaf_id) pairs added as support of an existing leaf."""
    created: list[str] = field(default_factory=list)
    """New leaf ids (new_leaf and standalone)."""
    description_updates: list[str] = field(default_factory=list)
    no_leaf: list[int] = field(default_factory=list)
    exhausted: list[int] = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)


@dataclass
class MergeOutcome:
    """What one merge did: survivor, absorbed skills, leaf id mapping and moved observations."""

    survivor: str
    absorbed: list[str]
    leaf_id_map: dict[str, dict[str, str]]
    """absorbed skill id → {old leaf id → new leaf id in the survivor}."""
    moved_obs_ids: dict[str, list[int]]
