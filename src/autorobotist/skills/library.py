"""The skill library (paper §3.3-3.6): the operations on L1 archetypes, L2 rules and L3 observations.

The records themselves (and the JSON text format) are in :mod:`autorobotist.skills.records`;
their names are also importable from here.

A :class:`Skill` is a three-level record: an L1 archetype (:class:`L1`: one structure word and a
10-25 word applicability condition), L2 rules (:class:`Leaf`, positive and negative, each with its
supporting evidence and running-mean gain) and L3 observations (:class:`Observation`: evaluated
child/parent bodies with fitness, gain and proposal attribution).  :class:`SkillLibrary` holds the
skills, the pool of unassigned observations and an audit trail, and applies already-parsed LLM
decisions (see :mod:`autorobotist.skills.parse`) deterministically.

Identifiers
- Leaf ids are ``pos_<k>`` / ``neg_<k>`` with ``k`` from the skill's ``next_leaf_id`` counter
  (one counter for both polarities, as in the paper's schema: ``pos_0``, ``neg_1``, ``pos_2`` ...).
- Observation ids are unique across the whole library: they come from the library-level counter
  ``SkillLibrary.next_obs_id`` (:meth:`SkillLibrary.new_observation`), so an observation keeps its id
  when it moves from the pool to a skill or between skills on a merge.  The per-skill
  ``next_obs_id`` (the paper's ``next_obs_id_counter``) counts the observations ever attached to the
  skill; it is bookkeeping only and never used as an id.

Evidence statistics
- ``Leaf.support`` is m_ℓ of eq. 2: the number of supporting observations that have a gain.
  Observations without a gain (cold-start bodies have no parent) are listed in ``Leaf.obs_ids`` but
  do not change ``support`` or ``avg_gain``.
- The skill weight (eq. 1) runs over the skill's L3 observations that have a gain.

The file format (``save``/``load``) is JSON with sorted keys, two-space indentation and integer rows
on one line, tagged with ``schema_version`` (:data:`SCHEMA_VERSION`).
"""

from __future__ import annotations

import copy
import json
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from autorobotist.design.body import Body
from autorobotist.sanitize import clip, scrub_text
from autorobotist.skills.parse import AddDecision, DiagnoseResult, MergeResult
from autorobotist.skills.records import (
    ATTEMPT_CAP,
    DELTA_MAX,
    L1,
    NEGATIVE,
    PATHS,
    POLARITY_PREFIX,
    POSITIVE,
    REATTRIBUTION_THRESHOLD,
    SCHEMA_VERSION,
    DiagnosisOutcome,
    DuplicateSkillError,
    Leaf,
    LibraryError,
    LibraryFormatError,
    MergeOutcome,
    Observation,
    SchemaVersionError,
    Skill,
    UnknownSkillError,
    base_task,
    body_list,
    from_fields,
    json_text,
    normalised_weights,
    opt_float,
    sample_skills,
    skill_weight,
)

__all__ = [
    "ATTEMPT_CAP",
    "DELTA_MAX",
    "L1",
    "NEGATIVE",
    "PATHS",
    "POLARITY_PREFIX",
    "POSITIVE",
    "REATTRIBUTION_THRESHOLD",
    "SCHEMA_VERSION",
    "DiagnosisOutcome",
    "DuplicateSkillError",
    "Leaf",
    "LibraryError",
    "LibraryFormatError",
    "MergeOutcome",
    "Observation",
    "RuleSwitches",
    "SchemaVersionError",
    "Skill",
    "SkillLibrary",
    "UnknownSkillError",
    "base_task",
    "json_text",
    "normalised_weights",
    "sample_skills",
    "skill_weight",
]

#: Longest rejection reason kept in the audit (a reason may quote an LLM answer).
MAX_REASON_CHARS = 500


# ----- the library ----------------------------------------------------------------------------
@dataclass(frozen=True)
class RuleSwitches:
    """How a library treats its rules: the agent's ``contested_rules`` / ``fold_claims`` / ``fold_duplicates``
    switches (:mod:`autorobotist.search.profiles`), set by the run, never saved with the library."""

    contest_rules: bool = True
    """Record ``rule_contested`` / ``rule_uncontested`` events (:meth:`SkillLibrary.review_polarity`)."""
    fold_claims: bool = True
    """Fold a claim held with both polarities into one rule (:meth:`SkillLibrary.resolve_contradictions`)."""
    fold_duplicates: bool = False
    """Fold copies of one rule (same claim, same polarity) into one rule (:meth:`SkillLibrary.fold_duplicate_rules`)."""


@dataclass
class SkillLibrary:
    """Skills by id, the unassigned observation pool, the audit trail and the obs-id counter.

    Audit events are dicts with at least ``event`` and ``gen``.  Events: ``add``, ``no_add``,
    ``merge``, ``new_leaf``, ``leaf_description_update``, ``obs_exhausted``, ``reattribution``,
    ``import`` and ``rejected`` (with ``op`` and ``reason``).
    """

    skills: dict[str, Skill] = field(default_factory=dict)
    unassigned: list[Observation] = field(default_factory=list)
    audit: list[dict[str, Any]] = field(default_factory=list)
    next_obs_id: int = 0
    delta_max: float = DELTA_MAX
    pool_reviewed_ids: list[int] = field(default_factory=list)
    """Pool observations already seen by a re-attribution pass."""
    schema_version: int = SCHEMA_VERSION

    def __post_init__(self) -> None:
        self.switches = RuleSwitches()
        """The run's rule switches: not library content, neither saved nor replaced by :meth:`load_state_dict`."""

    # ----- access -----------------------------------------------------------------------------
    def __contains__(self, skill_id: object) -> bool:
        return skill_id in self.skills

    def __len__(self) -> int:
        return len(self.skills)

    def get(self, skill_id: str) -> Skill:
        try:
            return self.skills[skill_id]
        except KeyError:
            raise UnknownSkillError(f"no skill {skill_id!r}; known: {sorted(self.skills)}") from None

    def _skill(self, skill: str | Skill) -> Skill:
        return self.get(skill.skill_id if isinstance(skill, Skill) else skill)

    def known_leaves(self) -> dict[str, set[str]]:
        """skill id → its leaf ids (the ``known_skill_leaves`` argument of ``parse_propose``)."""
        return {sid: s.leaf_ids() for sid, s in self.skills.items()}

    def observations(self) -> Iterator[tuple[str | None, Observation]]:
        """Every observation with the id of the skill holding it (None: the unassigned pool)."""
        for sid in sorted(self.skills):
            for o in self.skills[sid].observations:
                yield sid, o
        for o in self.unassigned:
            yield None, o

    def find_observation(self, obs_id: int) -> tuple[str | None, Observation] | None:
        return next(((sid, o) for sid, o in self.observations() if o.obs_id == obs_id), None)

    def _log(self, event: str, gen: int, **data: Any) -> dict[str, Any]:
        rec = {"event": event, "gen": int(gen), **data}
        self.audit.append(rec)
        return rec

    def note_rejections(self, op: str, reasons: Sequence[str], gen: int, **data: Any) -> None:
        """Record rejected items of an LLM answer (one ``rejected`` audit event each).

        A reason may quote the answer: it is clipped to :data:`MAX_REASON_CHARS` (the audit is
        copied into every library snapshot)."""
        for r in reasons:
            self._log("rejected", gen, op=op, reason=clip(str(r), MAX_REASON_CHARS), **data)

    # ----- observations and attribution -------------------------------------------------------
    def new_observation(
        self,
        child_body: Body | Sequence[Sequence[int]],
        task: str,
        scale: int,
        fitness: float | None,
        *,
        parent_body: Body | Sequence[Sequence[int]] | None = None,
        parent_fitness: float | None = None,
        valid: bool = True,
        proposed_skill: str | None = None,
        intended_leaf: str | None = None,
        path: str = "A",
        generation: int = 0,
        eval_index: int | None = None,
        refused_credit: dict[str, str] | None = None,
    ) -> Observation:
        """A new observation with the next library-wide id; gain = fitness − parent_fitness.

        The observation is not placed anywhere until :meth:`attribute` routes it.
        """
        if path not in PATHS:
            raise LibraryError(f"path must be one of {PATHS}, got {path!r}")
        fit, pfit = opt_float(fitness), opt_float(parent_fitness)
        gain = fit - pfit if fit is not None and pfit is not None else None
        obs = Observation(
            obs_id=self.next_obs_id,
            child_body=body_list(child_body) or [],
            parent_body=body_list(parent_body),
            task=task,
            scale=int(scale),
            fitness=fit,
            parent_fitness=pfit,
            gain=gain,
            valid=valid,
            proposed_skill=proposed_skill,
            intended_leaf=intended_leaf,
            path=path,
            generation=int(generation),
            eval_index=None if eval_index is None else int(eval_index),
            refused_credit=dict(refused_credit) if refused_credit else None,
        )
        self.next_obs_id += 1
        return obs

    def attribute(self, obs: Observation, skill_id: str | None) -> Skill | None:
        """Route ``obs`` to skill ``skill_id``'s L3, or to the unassigned pool when None.

        An observation taken from the pool (re-attribution) leaves it.  Raises
        :class:`LibraryError` when the observation already belongs to a skill.
        """
        where = self.find_observation(obs.obs_id)
        if where is not None and where[0] is not None:
            raise LibraryError(f"observation {obs.obs_id} already belongs to skill {where[0]!r}")
        skill = self.get(skill_id) if skill_id is not None else None
        if where is not None:
            self.unassigned = [o for o in self.unassigned if o.obs_id != obs.obs_id]
        self.next_obs_id = max(self.next_obs_id, obs.obs_id + 1)
        if skill is None:
            self.unassigned.append(obs)
            return None
        skill.observations.append(obs)
        skill.next_obs_id += 1
        return skill

    def update_targeted_leaf(self, skill: str | Skill, leaf_id: str, obs: Observation) -> Leaf:
        """A child that targeted ``leaf_id`` updates that rule's running mean (eq. 2).

        The update does not depend on where Attribute routed ``obs`` (paper §3.5: "if a child targeted
        a rule, its gain updates that rule's running mean"): the leaf lists the observation as support
        even when it lives in another skill or in the unassigned pool.  Only an observation held by
        ``skill`` itself and still rule-free is also assigned to the leaf (``obs.leaf_id``).
        """
        s = self._skill(skill)
        leaf = s.leaf(leaf_id)
        if leaf is None:
            raise LibraryError(
                f"skill {s.skill_id!r} has no leaf {leaf_id!r}; leaves: {sorted(s.leaf_ids())}"
            )
        leaf.add_evidence(obs.obs_id, obs.gain)
        if obs.leaf_id is None and s.observation(obs.obs_id) is not None:
            obs.leaf_id = leaf_id
        self.review_polarity(s.skill_id, obs.generation)
        return leaf

    # ----- add --------------------------------------------------------------------------------
    def add_skill(
        self,
        skill_id: str,
        task_family: Sequence[str],
        structure: str,
        condition: str,
        gen: int,
        inspired_obs_ids: Sequence[int] = (),
        reasoning: Mapping[str, Any] | None = None,
    ) -> Skill:
        """Create a skill with empty L2/L3 (at most one per generation is the caller's rule).

        Raises :class:`DuplicateSkillError` for an existing id and :class:`LibraryError` when the id,
        structure or condition break the naming rules.
        """
        if skill_id in self.skills:
            raise DuplicateSkillError(f"skill {skill_id!r} already exists")
        if not task_family:
            raise LibraryError(f"cannot add skill {skill_id!r}: task_family must name at least one task")
        skill = Skill(
            skill_id=skill_id,
            task_family=list(task_family),
            l1=L1(structure, condition),
            created_gen=gen,
            inspired_obs_ids=[int(o) for o in inspired_obs_ids],
        )
        self.skills[skill_id] = skill
        self._log(
            "add",
            gen,
            skill_id=skill_id,
            task_family=list(task_family),
            l1=skill.l1.to_dict(),
            inspired_obs_ids=list(skill.inspired_obs_ids),
            reasoning=dict(reasoning or {}),
        )
        return skill

    def apply_add(self, decision: AddDecision, gen: int) -> Skill | None:
        """Apply a parsed Add decision; refusals are recorded in the audit, never raised."""
        self.note_rejections("add", decision.rejected, gen)
        if not decision.accepted or decision.skill is None:
            self._log("no_add", gen, requested_action=decision.requested_action, reasoning=decision.reasoning)
            return None
        ns = decision.skill
        try:
            skill = self.add_skill(
                ns.skill_id,
                ns.task_family,
                ns.structure,
                ns.condition,
                gen,
                decision.inspired_obs_ids,
                decision.reasoning,
            )
        except LibraryError as exc:
            self.note_rejections("add", [str(exc)], gen)
            return None
        if decision.notes:  # normalisations and warnings (e.g. an L1 condition outside 10-25 words)
            self.audit[-1]["notes"] = list(decision.notes)
        return skill

    # ----- diagnose ---------------------------------------------------------------------------
    def apply_diagnosis(self, skill_id: str, parsed: DiagnoseResult, gen: int) -> DiagnosisOutcome:
        """Apply a parsed Diagnose answer to skill ``skill_id``.

        - ``match_existing``: the observation supports the leaf (eq. 2) and is assigned to it; a
          description update overwrites or appends to the leaf description (old text kept in the audit).
        - ``new_leaf``: a leaf with the next id is created from the observation.
        - ``no_leaf`` (and every observation in ``parsed.unresolved``): ``attempts`` += 1; at
          :data:`ATTEMPT_CAP` the observation is marked ``exhausted`` and stays rule-free for good.
        - standalone leaves: created only when at least 2 supporting observations exist in this skill;
          supporting observations that are still rule-free are assigned to the new leaf.
        Items that do not fit the library state are rejected with a reason (audit ``rejected``).
        """
        skill = self.get(skill_id)
        out = DiagnosisOutcome(skill_id)
        self.note_rejections("diagnose", parsed.rejected, gen, skill_id=skill_id)

        def reject(reason: str) -> None:
            out.rejected.append(reason)
            self.note_rejections("diagnose", [reason], gen, skill_id=skill_id)

        def bump(obs: Observation) -> None:
            obs.attempts = min(obs.attempts + 1, ATTEMPT_CAP)
            out.no_leaf.append(obs.obs_id)
            if obs.attempts >= ATTEMPT_CAP:
                obs.exhausted = True
                out.exhausted.append(obs.obs_id)
                self._log("obs_exhausted", gen, skill_id=skill_id, obs_id=obs.obs_id, attempts=obs.attempts)

        for a in parsed.assignments:
            obs = skill.observation(a.obs_id)
            if obs is None:
                reject(f"obs {a.obs_id} does not belong to skill {skill_id!r}")
                continue
            if not obs.pending:
                state = f"assigned to {obs.leaf_id}" if obs.leaf_id else "exhausted"
                reject(f"obs {a.obs_id} is not awaiting a decision ({state})")
                continue
            if a.decision == "match_existing":
                leaf = skill.leaf(a.leaf_id or "")
                if leaf is None:
                    reject(f"obs {a.obs_id}: skill {skill_id!r} has no leaf {a.leaf_id!r}")
                    continue
                leaf.add_evidence(obs.obs_id, obs.gain)
                obs.leaf_id = leaf.leaf_id
                out.matched.append((obs.obs_id, leaf.leaf_id))
                up = a.description_update
                if up is not None:
                    old = leaf.description
                    leaf.description = (
                        up.text if up.mode == "overwrite" else f"{old.rstrip()} {up.text}".strip()
                    )
                    out.description_updates.append(leaf.leaf_id)
                    self._log(
                        "leaf_description_update",
                        gen,
                        skill_id=skill_id,
                        leaf_id=leaf.leaf_id,
                        mode=up.mode,
                        old=old,
                        new=leaf.description,
                        obs_id=obs.obs_id,
                    )
            elif a.decision == "new_leaf":
                leaf = skill.new_leaf(a.polarity or POSITIVE, a.claim or "", a.description or "", gen)
                leaf.add_evidence(obs.obs_id, obs.gain)
                obs.leaf_id = leaf.leaf_id
                out.created.append(leaf.leaf_id)
                self._log("new_leaf", gen, skill_id=skill_id, leaf=leaf.to_dict(), source="new_leaf")
            else:
                bump(obs)

        for st in parsed.standalone:
            members = [skill.observation(o) for o in st.supporting_obs_ids]
            found = [o for o in members if o is not None]
            missing = [oid for oid, o in zip(st.supporting_obs_ids, members, strict=True) if o is None]
            if len(found) < 2:
                reject(
                    f"standalone leaf {st.claim!r}: needs >= 2 supporting observations of skill "
                    f"{skill_id!r}, found {len(found)} (not in skill: {missing})"
                )
                continue
            leaf = skill.new_leaf(st.polarity, st.claim, st.description, gen)
            for o in found:
                leaf.add_evidence(o.obs_id, o.gain)
                if o.leaf_id is None:
                    o.leaf_id = leaf.leaf_id
            out.created.append(leaf.leaf_id)
            self._log(
                "new_leaf",
                gen,
                skill_id=skill_id,
                leaf=leaf.to_dict(),
                source="standalone",
                ignored_obs_ids=missing,
            )

        for oid in parsed.unresolved:
            obs = skill.observation(oid)
            if obs is not None and obs.pending:
                bump(obs)
        self.fold_duplicate_rules(skill_id, gen)
        self.resolve_contradictions(skill_id, gen)
        self.review_polarity(skill_id, gen)
        return out

    # ----- rule polarity ------------------------------------------------------------------------
    def review_polarity(self, skill_id: str, gen: int) -> list[dict[str, Any]]:
        """Record when a rule of ``skill_id`` becomes contested (its ḡ has the sign against its polarity with
        support ≥ :data:`~autorobotist.skills.records.CONTEST_SUPPORT`) or stops being so: one
        ``rule_contested`` / ``rule_uncontested`` audit event per change.  The state itself is derived
        (:attr:`Leaf.contested`): prompts list a contested rule apart from the rules of its polarity, the
        offline heuristic neither targets nor avoids it, and Attribute / Add no longer see it as a top
        positive leaf.  Returns the events logged; none when :attr:`RuleSwitches.contest_rules` is off."""
        skill = self.get(skill_id)
        if not self.switches.contest_rules:
            return []
        last: dict[str, bool] = {}
        for e in self.audit:
            if e.get("event") in ("rule_contested", "rule_uncontested") and e.get("skill_id") == skill_id:
                last[str(e.get("leaf_id"))] = e["event"] == "rule_contested"
        events = []
        for lf in skill.leaves:
            if lf.contested != last.get(lf.leaf_id, False):
                events.append(self._log(
                    "rule_contested" if lf.contested else "rule_uncontested", gen, skill_id=skill_id,
                    leaf_id=lf.leaf_id, claim=lf.claim, polarity=lf.polarity, avg_gain=lf.avg_gain,
                    support=lf.support,
                    reason=(f"a {lf.polarity} rule whose mean gain is {lf.avg_gain:+.3f} over {lf.support} "
                            "observations: the evidence runs against it" if lf.contested else
                            f"its mean gain ({lf.avg_gain:+.3f}) agrees with its polarity again")))
        return events

    def cross_skill_contradictions(self, task: str | None = None) -> list[dict[str, Any]]:
        """Claims (compared in snake_case) held as a positive rule by one skill and a negative rule by another
        (of ``task``'s family when given): ``[{claim, rules: [{skill_id, leaf_id, polarity, avg_gain,
        support}]}]`` sorted by claim.  Not folded: skills are different archetypes, where a sub-pattern may
        help one and hurt the other; ``library show``, the report and an import list them so neither
        polarity is read as a general rule."""
        from autorobotist.skills.rules import normalise_name

        skills = self.retrieve(task) if task is not None else [self.skills[s] for s in sorted(self.skills)]
        by_claim: dict[str, list[dict[str, Any]]] = {}
        for s in skills:
            for lf in s.leaves:
                by_claim.setdefault(normalise_name(lf.claim), []).append(
                    {"skill_id": s.skill_id, "leaf_id": lf.leaf_id, "polarity": lf.polarity,
                     "avg_gain": lf.avg_gain, "support": lf.support})
        out = []
        for claim in sorted(by_claim):
            rules = by_claim[claim]
            if len({r["skill_id"] for r in rules}) > 1 and len({r["polarity"] for r in rules}) == 2:
                out.append({"claim": claim, "rules": rules})
        return out

    # ----- contradictory rules ----------------------------------------------------------------
    def fold_duplicate_rules(self, skill_id: str, gen: int) -> list[dict[str, Any]]:
        """Fold every group of rules of one skill stating the same claim with the same polarity into one rule.

        The pooled rule has support Σ m and ḡ = Σ m·ḡ / Σ m (the mean of all their supporting gains) and keeps
        the polarity; the survivor is the leaf with the most support (then the older one, then the smaller
        id): it keeps its id and description; the others are removed, their observations re-assigned to it,
        and a ``duplicates_folded`` audit event keeps the folded leaves with their evidence and the old → new
        id map.  Returns those events; none when :attr:`fold_duplicates` is off (every copy stays, as the
        paper's Merge preserves the rules of absorbed skills).
        """
        skill = self.get(skill_id)
        if not self.switches.fold_duplicates:
            return []
        events: list[dict[str, Any]] = []
        for group in skill.duplicates():
            support, mean = _pooled(group)
            keep = sorted(group, key=lambda lf: (-lf.support, lf.created_gen, lf.leaf_id))[0]
            before = [lf.to_dict() for lf in group]
            id_map = _fold_into(skill, group, keep, support, mean)
            events.append(self._log(
                "duplicates_folded", gen, skill_id=skill_id, claim=keep.claim, survivor=keep.leaf_id,
                polarity=keep.polarity, support=support, avg_gain=float(mean), leaf_id_map=id_map, folded=before,
                reason="several rules of one skill stated the same claim with the same polarity; one rule now "
                       "carries their pooled evidence",
            ))
        return events

    def resolve_contradictions(self, skill_id: str, gen: int) -> list[dict[str, Any]]:
        """Fold every claim held as both a positive and a negative rule of one skill into one rule.

        The pooled rule has support Σ m and ḡ = Σ m·ḡ / Σ m over the folded leaves (the mean of all
        their supporting gains), and its polarity is the sign of that ḡ (a tie keeps the polarity with
        more support, then the older leaf).  The survivor is the leaf of that polarity with the most
        support (then the older one): it keeps its id and description; the others are removed, their
        observations re-assigned to the survivor, and a ``contradiction_resolved`` audit event keeps the
        folded leaves with their evidence and the old → new id map.  Returns those events; none when
        :attr:`fold_claims` is off (both rules stay, as in the paper).
        """
        skill = self.get(skill_id)
        if not self.switches.fold_claims:
            return []
        events: list[dict[str, Any]] = []
        for group in skill.contradictions():
            support, mean = _pooled(group)
            if mean > 0:
                polarity = POSITIVE
            elif mean < 0:
                polarity = NEGATIVE
            else:
                by_pol = {p: sum(lf.support for lf in group if lf.polarity == p) for p in (POSITIVE, NEGATIVE)}
                polarity = max((POSITIVE, NEGATIVE), key=lambda p: (by_pol[p], -min(
                    (lf.created_gen for lf in group if lf.polarity == p), default=gen)))
            keep = sorted((lf for lf in group if lf.polarity == polarity),
                          key=lambda lf: (-lf.support, lf.created_gen, lf.leaf_id))[0]
            before = [lf.to_dict() for lf in group]
            id_map = _fold_into(skill, group, keep, support, mean)
            events.append(self._log(
                "contradiction_resolved", gen, skill_id=skill_id, claim=keep.claim, survivor=keep.leaf_id,
                polarity=polarity, support=support, avg_gain=float(mean), leaf_id_map=id_map, folded=before,
                reason="the same claim was held as a positive and a negative rule; one rule now carries the "
                       "pooled evidence and the sign of its mean gain",
            ))
        return events

    # ----- merge ------------------------------------------------------------------------------
    def merge(
        self, cluster_skill_ids: Sequence[str], group_label: str, reason: str, gen: int
    ) -> MergeOutcome:
        """Merge the skills of one cluster into the one with the most evidence.

        The survivor is the skill with the most L3 observations, then the most total leaf support,
        then the most leaves, then the earliest ``created_gen``, then the smallest id; it keeps its id
        (so references elsewhere stay valid).  The skills must share a task (task names compared
        without grid suffix).  Every leaf of an absorbed skill is appended to the survivor with a new id
        from the survivor's counter (polarity kept); every observation moves with its ``leaf_id``
        renumbered (``intended_leaf`` / ``proposed_skill`` keep their proposal-time values; the audit
        record's ``leaf_id_map`` resolves them).  Raises :class:`LibraryError` if the cluster is invalid.
        """
        ids = list(dict.fromkeys(cluster_skill_ids))
        if len(ids) < 2:
            raise LibraryError(f"a merge needs at least 2 distinct skills, got {ids}")
        skills = [self.get(s) for s in ids]
        shared = set.intersection(*({base_task(t) for t in s.task_family} for s in skills))
        if not shared:
            families = {s.skill_id: s.task_family for s in skills}
            raise LibraryError(
                f"skills {ids} share no task family ({families}); merges stay within one family"
            )
        ranked = sorted(
            skills,
            key=lambda s: (*(-x for x in s.evidence_key()), s.created_gen, s.skill_id),
        )
        survivor, absorbed = ranked[0], sorted(ranked[1:], key=lambda s: s.skill_id)
        leaf_map: dict[str, dict[str, str]] = {}
        moved: dict[str, list[int]] = {}
        for s in absorbed:
            mapping: dict[str, str] = {}
            for lf in s.leaves:
                new_id = f"{POLARITY_PREFIX[lf.polarity]}_{survivor.next_leaf_id}"
                survivor.next_leaf_id += 1
                mapping[lf.leaf_id] = new_id
                moved_leaf = copy.deepcopy(lf)
                moved_leaf.leaf_id = new_id
                (survivor.positive if lf.polarity == POSITIVE else survivor.negative).append(moved_leaf)
            for o in s.observations:
                if o.leaf_id is not None:
                    o.leaf_id = mapping.get(o.leaf_id, o.leaf_id)
                survivor.observations.append(o)
            survivor.next_obs_id += len(s.observations)
            moved[s.skill_id] = [o.obs_id for o in s.observations]
            leaf_map[s.skill_id] = mapping
            for t in s.task_family:
                if t not in survivor.task_family:
                    survivor.task_family.append(t)
            for oid in s.inspired_obs_ids:
                if oid not in survivor.inspired_obs_ids:
                    survivor.inspired_obs_ids.append(oid)
            survivor.merged_from.extend([s.skill_id, *s.merged_from])
            del self.skills[s.skill_id]
        self._log(
            "merge",
            gen,
            survivor=survivor.skill_id,
            absorbed=[s.skill_id for s in absorbed],
            group_label=group_label,
            reason=reason,
            leaf_id_map=leaf_map,
            moved_obs_ids=moved,
            absorbed_l1={s.skill_id: s.l1.to_dict() for s in absorbed},
            absorbed_sources={s.skill_id: s.source for s in absorbed if s.source},
        )
        self.fold_duplicate_rules(survivor.skill_id, gen)
        self.resolve_contradictions(survivor.skill_id, gen)
        self.review_polarity(survivor.skill_id, gen)
        return MergeOutcome(survivor.skill_id, [s.skill_id for s in absorbed], leaf_map, moved)

    def apply_merge(self, parsed: MergeResult, gen: int) -> list[MergeOutcome]:
        """Apply every cluster of a parsed Merge answer; invalid clusters are recorded, not raised."""
        self.note_rejections("merge", parsed.rejected, gen)
        out: list[MergeOutcome] = []
        for c in parsed.clusters:
            try:
                out.append(self.merge(c.skill_ids, c.group_label, c.reason, gen))
            except LibraryError as exc:
                self.note_rejections("merge", [str(exc)], gen, skill_ids=list(c.skill_ids))
        return out

    # ----- re-attribution of the pool ---------------------------------------------------------
    def reattribution_due(self, threshold: int = REATTRIBUTION_THRESHOLD) -> bool:
        """True when at least ``threshold`` pool observations have not been through a re-attribution.

        Initially this is "the pool size reached the threshold"; after a pass
        (:meth:`apply_reattribution`) the observations left in the pool only count again with 30 new ones.
        """
        reviewed = set(self.pool_reviewed_ids)
        return sum(1 for o in self.unassigned if o.obs_id not in reviewed) >= threshold

    def apply_reattribution(self, assignments: Mapping[int, str | None], gen: int) -> dict[int, str]:
        """Move pool observations to the skills named in ``assignments`` (obs_id → skill id or None).

        Unknown skill ids are recorded as rejections; all observations still in the pool are marked
        as reviewed.  Returns the moves made (obs_id → skill id).
        """
        moved: dict[int, str] = {}
        for obs in list(self.unassigned):
            sid = assignments.get(obs.obs_id)
            if sid is None:
                continue
            if sid not in self.skills:
                self.note_rejections("reattribution", [f"obs {obs.obs_id}: unknown skill id {sid!r}"], gen)
                continue
            self.attribute(obs, sid)
            moved[obs.obs_id] = sid
        self.pool_reviewed_ids = [o.obs_id for o in self.unassigned]
        self._log(
            "reattribution",
            gen,
            moved={str(k): v for k, v in moved.items()},
            left_in_pool=len(self.unassigned),
        )
        return moved

    # ----- retrieval and sampling -------------------------------------------------------------
    def retrieve(self, task: str, scale: int | None = None, imported_only: bool = False) -> list[Skill]:
        """Skills whose task family contains ``task`` (grid suffixes ignored), in a stable order.

        ``scale`` does not filter (transfer relies on skills learnt at another scale); it orders the
        result: skills with evidence at ``scale`` (see :attr:`Skill.scales`) first, then the others,
        each group by skill id.  ``imported_only`` keeps only imported skills (prior-only generations).
        """
        want = base_task(task)
        found = [
            s
            for s in self.skills.values()
            if want in {base_task(t) for t in s.task_family} and (s.imported or not imported_only)
        ]
        return sorted(found, key=lambda s: (scale is not None and scale not in s.scales, s.skill_id))

    def weights(self, skills: Sequence[Skill]) -> np.ndarray:
        """Normalised eq. 1 weights, shape ``(len(skills),)``."""
        return normalised_weights(skills, self.delta_max)

    def sample(self, skills: Sequence[Skill], rng: np.random.Generator, k: int) -> list[Skill]:
        """``k`` skills drawn with replacement by normalised weight (one skill per slot)."""
        return sample_skills(skills, rng, k, self.delta_max)

    # ----- transfer ---------------------------------------------------------------------------
    def import_library(
        self,
        src: SkillLibrary,
        gen: int,
        source: Mapping[str, Any] | None = None,
        add_tasks: Sequence[str] = (),
    ) -> list[str]:
        """Copy ``src``'s skills in as priors: L1 and L2 kept, L3 dropped.

        Leaves keep ``support`` and ``avg_gain`` but their ``obs_ids`` are cleared; skills are marked
        ``imported`` with ``source`` (caller info such as the source experiment and grid, plus the
        source skill id, its scales and creation generation).  ``add_tasks`` are appended to every
        imported task family (e.g. the target task of a cross-task transfer).  A skill whose id
        already exists here is skipped and recorded as rejected.  Returns the imported ids.
        """
        done: list[str] = []
        for sid in sorted(src.skills):
            s = src.skills[sid]
            if sid in self.skills:
                self.note_rejections("import", [f"skill {sid!r} already exists; not imported"], gen)
                continue
            new = copy.deepcopy(s)
            new.observations = []
            new.next_obs_id = 0
            new.inspired_obs_ids = []
            for lf in new.leaves:
                lf.obs_ids = []
            for t in add_tasks:
                if t not in new.task_family:
                    new.task_family.append(t)
            info = dict(source or {})
            info.update(skill_id=sid, scales=s.scales, created_gen=s.created_gen, imported_gen=int(gen))
            if s.source:
                info["previous_source"] = copy.deepcopy(s.source)
            new.source = info
            new.imported = True
            new.created_gen = int(gen)
            self.skills[sid] = new
            done.append(sid)
        self._log("import", gen, skill_ids=done, source=dict(source or {}))
        for sid in done:  # a library written before contradictions were folded may still hold some
            self.fold_duplicate_rules(sid, gen)
            self.resolve_contradictions(sid, gen)
            self.review_polarity(sid, gen)
        clashes = [c for c in self.cross_skill_contradictions()
                   if any(r["skill_id"] in done for r in c["rules"])]
        if clashes:
            self._log("import_contradictions", gen, contradictions=clashes,
                      reason="the same claim is a positive rule of one skill and a negative rule of another: "
                             "archetype-dependent, not a general rule")
        return done

    # ----- persistence ------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "schema_version": SCHEMA_VERSION,
            "delta_max": self.delta_max,
            "next_obs_id": self.next_obs_id,
            "skills": {sid: self.skills[sid].to_dict() for sid in sorted(self.skills)},
            "unassigned": [o.to_dict() for o in self.unassigned],
            "pool_reviewed_ids": list(self.pool_reviewed_ids),
            "audit": copy.deepcopy(self.audit),
        }

    @classmethod
    def from_dict(cls, d: Any) -> SkillLibrary:
        """Build a library from :meth:`to_dict` output; checks the schema version first."""
        if not isinstance(d, dict):
            raise LibraryFormatError(f"a skill library must be a JSON object, got {type(d).__name__}")
        if "schema_version" not in d:
            raise SchemaVersionError(
                f"skill library has no 'schema_version' field (this code reads version {SCHEMA_VERSION})"
            )
        v = d["schema_version"]
        if isinstance(v, bool) or not isinstance(v, int):
            raise SchemaVersionError(f"skill library schema_version must be an integer, got {v!r}")
        if v > SCHEMA_VERSION:
            raise SchemaVersionError(
                f"skill library schema_version {v} is newer than this code supports ({SCHEMA_VERSION}); "
                "upgrade autorobotist"
            )
        if v != SCHEMA_VERSION:
            raise SchemaVersionError(f"unknown skill library schema_version {v}; expected {SCHEMA_VERSION}")
        d = from_fields(cls, d, "skill library")
        skills_raw = d.get("skills", {})
        if not isinstance(skills_raw, dict):
            raise LibraryFormatError("skill library: 'skills' must be an object keyed by skill id")
        skills: dict[str, Skill] = {}
        for sid in sorted(skills_raw):
            s = Skill.from_dict(skills_raw[sid], f"skills[{sid!r}]")
            if s.skill_id != sid:
                raise LibraryFormatError(f"skills[{sid!r}] holds a skill with id {s.skill_id!r}")
            skills[sid] = s
        lib = cls(
            skills=skills,
            unassigned=[
                Observation.from_dict(x, f"unassigned[{i}]") for i, x in enumerate(d.get("unassigned", []))
            ],
            audit=list(d.get("audit", [])),
            next_obs_id=int(d.get("next_obs_id", 0)),
            delta_max=float(d.get("delta_max", DELTA_MAX)),
            pool_reviewed_ids=[int(o) for o in d.get("pool_reviewed_ids", [])],
        )
        ids = [o.obs_id for _, o in lib.observations()]
        if len(ids) != len(set(ids)):
            dup = sorted({i for i in ids if ids.count(i) > 1})
            raise LibraryFormatError(f"skill library: observation ids {dup} occur more than once")
        if ids and max(ids) >= lib.next_obs_id:
            lib.next_obs_id = max(ids) + 1
        return lib

    def state_dict(self) -> dict[str, Any]:
        return self.to_dict()

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        other = SkillLibrary.from_dict(dict(state))
        for f in fields(self):
            setattr(self, f.name, getattr(other, f.name))

    def to_json(self) -> str:
        return json_text(self.to_dict()) + "\n"

    def save(self, path: str | Path) -> None:
        """Write the library as diff-friendly JSON (atomically: temp file, then rename)."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(scrub_text(self.to_json()))
        os.replace(tmp, p)

    @classmethod
    def load(cls, path: str | Path) -> SkillLibrary:
        p = Path(path)
        if not p.exists():
            raise LibraryFormatError(f"{p}: no such skill library file")
        try:
            data = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise LibraryFormatError(f"{p}: not valid JSON ({exc.msg} at line {exc.lineno})") from exc
        try:
            return cls.from_dict(data)
        except LibraryError as exc:
            raise type(exc)(f"{p}: {exc}") from exc

    def snapshot(self) -> SkillLibrary:
        """An independent deep copy."""
        return copy.deepcopy(self)


def _pooled(group: Sequence[Leaf]) -> tuple[int, float]:
    """(Σ m, Σ m·ḡ / Σ m) of ``group``: the support and mean of all their supporting gains (0.0 without any)."""
    support = sum(lf.support for lf in group)
    return support, (math.fsum(lf.support * lf.avg_gain for lf in group) / support if support else 0.0)


def _fold_into(skill: Skill, group: Sequence[Leaf], keep: Leaf, support: int, mean: float) -> dict[str, str]:
    """Fold every leaf of ``group`` but ``keep`` into ``keep``: their observation ids join its own, they leave
    the skill, ``keep`` takes the pooled ``support`` / ``mean`` and the skill's observations follow the new
    ids.  Returns the old → new leaf id map."""
    folded = [lf for lf in group if lf is not keep]
    for lf in folded:
        for oid in lf.obs_ids:
            if oid not in keep.obs_ids:
                keep.obs_ids.append(oid)
        (skill.positive if lf.polarity == POSITIVE else skill.negative).remove(lf)
    keep.support, keep.avg_gain = support, float(mean)
    id_map = {lf.leaf_id: keep.leaf_id for lf in folded}
    for o in skill.observations:
        if o.leaf_id in id_map:
            o.leaf_id = keep.leaf_id
    return id_map
