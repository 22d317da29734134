"""``offline`` — a deterministic, network-free heuristic designer that answers every operation.

It reads ``req.context`` (never the prompt text) and answers in exactly the JSON schemas of
``docs/llm-operations.md`` / paper Appendix A, so its output goes through the same parser as a real
LLM's.  Decisions come from scale-free structural descriptors of bodies (:func:`body_descriptors`):
actuator share, horizontal-vs-vertical actuator balance, left-right symmetry, ground support and
feet count, height / width profile, fill ratio, rigid and soft shares, centre of mass.

The descriptors are in :mod:`autorobotist.llm.descriptors`, the vocabulary in
:mod:`autorobotist.llm.vocabulary` (their names are importable from here too); this module is the
backend.  Skills that ``add`` creates name a structure word (arch, crawler, column, ...) and a condition built
from a fixed phrase vocabulary; :func:`text_targets` maps such texts (and keyword-bearing LLM texts)
back to descriptor targets, which ``propose`` moves parents toward and ``attribute`` / ``merge``
compare against.  Randomness is seeded from a hash of (operation, prompt): the same request gives
the same text.  No text it writes contains voxel coordinates or row/column indices.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from autorobotist.design.body import Body, BodyFormatError
from autorobotist.design.validity import is_valid
from autorobotist.llm.base import ERR_BAD_CONTEXT, OPERATIONS, LLMBackend, LLMRequest, LLMResponse
from autorobotist.llm.descriptors import CLEAR_CHANGE, DESCRIPTORS, SCALE, body_descriptors, classify_structure
from autorobotist.llm.vocabulary import (
    CHANGE_BY_CLAIM,
    CHANGES,
    LEAF_STEP,
    PHRASES,
    SNAKE_CASE,
    STRUCTURES,
    Phrase,
    change_phrase,
    structure_word,
    target_distance,
    text_targets,
    value_phrase,
    value_word,
)

OFFLINE_LABEL = "offline heuristic — no language model"

# ----- the backend -------------------------------------------------------------------------------
class OfflineBackend(LLMBackend):
    """Deterministic heuristic designer (see the module docstring).

    ``attribute_threshold``: largest descriptor distance at which a design is attributed to a skill;
    ``duplicate_threshold``: distance below which ``add`` treats a candidate as an existing skill;
    ``merge_threshold``: distance below which same-word skills are merged;
    ``max_candidates``: single-voxel edits scored per greedy step of ``propose``.
    """

    name = "offline"
    is_language_model = False

    def __init__(
        self,
        *,
        attribute_threshold: float = 0.12,
        duplicate_threshold: float = 0.08,
        merge_threshold: float = 0.05,
        max_candidates: int = 160,
    ) -> None:
        super().__init__()
        self.attribute_threshold = attribute_threshold
        self.duplicate_threshold = duplicate_threshold
        self.merge_threshold = merge_threshold
        self.max_candidates = max_candidates

    @property
    def label(self) -> str:
        return OFFLINE_LABEL

    def _complete(self, req: LLMRequest) -> LLMResponse:
        if req.operation not in OPERATIONS:
            raise ValueError(f"unknown LLM operation {req.operation!r}; expected one of {list(OPERATIONS)}")
        t0 = time.perf_counter()
        seed_text = req.prompt or json.dumps(req.context, sort_keys=True, default=str)
        digest = hashlib.sha256(f"{req.operation}\0{seed_text}".encode()).digest()
        rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
        handler = getattr(self, f"_op_{req.operation}")
        try:
            answer = handler(req.context or {}, rng)
        except (KeyError, TypeError, ValueError, BodyFormatError) as exc:
            return LLMResponse(
                text="",
                tokens_in=len(req.prompt) // 4,
                latency_s=time.perf_counter() - t0,
                error=f"offline backend cannot answer {req.operation}: {type(exc).__name__}: {exc}",
                error_kind=ERR_BAD_CONTEXT,
                model="offline-heuristic",
            )
        text = json.dumps(answer, indent=None, separators=(", ", ": "))
        return LLMResponse(
            text=text,
            tokens_in=len(req.prompt) // 4,
            tokens_out=len(text) // 4,
            latency_s=time.perf_counter() - t0,
            model="offline-heuristic",
        )

    # ----- propose_init ---------------------------------------------------------------------------
    def _op_propose_init(self, ctx: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
        n = int(ctx.get("grid_size", 5))
        n_designs = int(ctx.get("n_designs", 1))
        if n < 2 or n_designs < 0:
            raise ValueError(f"grid_size must be >= 2 and n_designs >= 0, got {n} and {n_designs}")
        words = list(_TEMPLATE_WORDS)
        start = int(rng.integers(len(words)))
        # a transfer run's cold start: half of the designs instantiate the imported skills' archetypes
        prior: list[str] = []
        for s in ctx.get("skills") or []:
            l1 = (s.get("l1") or {}) if isinstance(s, Mapping) else {}
            w = structure_word(l1.get("structure"), l1.get("condition")) if isinstance(l1, Mapping) else None
            if w in _TEMPLATE_WORDS and w not in prior:
                prior.append(w)
        n_prior = n_designs // 2 if prior else 0
        designs: list[dict[str, Any]] = []
        seen: set[str] = set()
        attempts = 0
        while len(designs) < n_designs and attempts < 50 * max(1, n_designs):
            if len(designs) < n_prior and attempts < 25 * max(1, n_designs):
                word = prior[attempts % len(prior)]
            else:
                word = words[(start + attempts) % len(words)]
            attempts += 1
            grid = _template(word, n, rng)
            body = Body(grid)
            if not is_valid(body, n) or body.hash in seen:
                continue
            seen.add(body.hash)
            d = body_descriptors(body)
            shape = STRUCTURES[classify_structure(d)].base
            designs.append(
                {
                    "body": body.to_list(),
                    "reasoning": (
                        f"{shape.capitalize()}; "
                        f"{value_phrase('actuator_share', d['actuator_share'])}, "
                        f"{value_phrase('symmetry', d['symmetry'])}, "
                        f"{value_phrase('feet', d['feet'])} on the ground."
                    ),
                }
            )
        if len(designs) < n_designs:
            raise ValueError(f"could not build {n_designs} distinct valid {n}x{n} designs")
        return {"designs": designs}

    # ----- propose --------------------------------------------------------------------------------
    def _op_propose(self, ctx: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
        parent = Body.from_list(ctx["parent_body"])
        n = int(ctx.get("grid_size") or parent.size)
        if not is_valid(parent, n):
            raise ValueError("parent_body is not a valid body of the stated grid size")
        lo, hi = (int(x) for x in ctx.get("mutation_range") or (1, 3 if n <= 5 else 10))
        lo, hi = max(1, lo), max(max(1, lo), hi)
        slots = list(ctx.get("slots") or [])
        if not slots:
            slots = [
                {"slot_index": i, "skill_id": None, "l1": None, "leaves": []}
                for i in range(int(ctx.get("n_designs", 1)))
            ]
        taken = {parent.hash}
        for h in ctx.get("history") or []:
            try:
                taken.add(Body.from_list(h["child_body"]).hash)
            except (BodyFormatError, KeyError, TypeError):
                continue
        ref = [
            body_descriptors(Body.from_list(r["body"]))
            for r in ctx.get("reference_bodies") or []
            if isinstance(r, Mapping) and r.get("body")
        ]
        parent_d = body_descriptors(parent)
        designs = []
        failure = ""
        for i, slot in enumerate(slots):
            targets, weights, leaf_id, direction, avoid = self._slot_targets(slot, parent_d, ref, rng)
            try:
                child, k = self._edit_toward(parent, targets, weights, avoid, lo, hi, taken, rng)
            except ValueError as exc:  # leave the slot out: the agent fills it by GA mutation
                failure = str(exc)
                continue
            taken.add(child.hash)
            cd = body_descriptors(child)
            designs.append(
                {
                    "slot_index": slot.get("slot_index", i),
                    "body": child.to_list(),
                    "reasoning": _propose_reason(k, direction, parent_d, cd, targets),
                    "based_on_skill": slot.get("skill_id"),
                    "intended_leaf_id": leaf_id,
                }
            )
        if slots and not designs:
            raise ValueError(failure)
        return {"designs": designs}

    def _slot_targets(
        self,
        slot: Mapping[str, Any],
        parent_d: Mapping[str, float],
        ref: list[dict[str, float]],
        rng: np.random.Generator,
    ) -> tuple[dict[str, float], dict[str, float], str | None, str, list[dict[str, float]]]:
        """Targets/weights of one slot, its intended leaf, a direction sentence, leaf targets to avoid."""
        l1 = slot.get("l1") or {}
        structure = l1.get("structure") if isinstance(l1, Mapping) else None
        condition = l1.get("condition") if isinstance(l1, Mapping) else None
        targets = text_targets(condition, structure)
        weights = dict.fromkeys(targets, 1.0)
        word = structure_word(structure, condition)
        if targets:
            direction = f"toward the {word or 'assigned'} archetype"
        elif not slot.get("skill_id"):
            # no skill (cold start): explore toward a randomly drawn archetype, at half weight
            word = str(rng.choice(list(STRUCTURES)))
            targets = dict(STRUCTURES[word].targets)
            weights = dict.fromkeys(targets, 0.5)
            direction = f"exploring toward a {word} archetype"
        else:
            direction = "exploratory edit (the skill text names no recognisable structure)"
        if ref:  # reference designs: weak targets on the descriptors the skill leaves open
            for k in ("actuator_share", "symmetry", "support", "fill", "h_share"):
                if k not in targets:
                    targets[k] = float(np.mean([r[k] for r in ref]))
                    weights[k] = 0.3
        leaves = [lf for lf in slot.get("leaves") or [] if isinstance(lf, Mapping) and lf.get("leaf_id")]
        # a contested rule (its evidence runs against its polarity) is neither targeted nor avoided
        leaves = [lf for lf in leaves if not lf.get("contested")]
        positive = [lf for lf in leaves if str(lf.get("polarity", "")).startswith("pos")]
        avoid = [
            t
            for t in (_leaf_targets(lf, parent_d) for lf in leaves if str(lf.get("polarity", "")).startswith("neg"))
            if t
        ]
        leaf_id = None
        if positive:
            gains = np.array([float(lf.get("avg_gain") or 0.0) for lf in positive])
            support = np.array([float(lf.get("support") or 0.0) for lf in positive])
            # Thompson-style draw: mean gain plus noise that shrinks with support, so slots sharing a
            # skill try different leaves while well-supported good leaves win most often
            spread = float(np.abs(gains).mean()) + 1e-6
            score = gains + spread * rng.standard_normal(len(positive)) / np.sqrt(1.0 + support)
            chosen = positive[int(np.argmax(score))]
            leaf_id = str(chosen["leaf_id"])
            lt = _leaf_targets(chosen, parent_d)
            for k, v in lt.items():
                targets[k] = v
                weights[k] = 2.0
            direction += f" using the positive rule {chosen.get('claim') or leaf_id}"
        return targets, weights, leaf_id, direction, avoid

    def _edit_toward(
        self,
        parent: Body,
        targets: Mapping[str, float],
        weights: Mapping[str, float],
        avoid: list[dict[str, float]],
        lo: int,
        hi: int,
        taken: set[str],
        rng: np.random.Generator,
    ) -> tuple[Body, int]:
        """Greedy k-voxel edit (k in [lo, hi]) lowering the target distance; valid, new, distinct cells."""
        n_cells = parent.grid.size
        hi = min(hi, n_cells)
        lo = min(lo, hi)
        ks = list(range(lo, hi + 1))
        first_k = int(rng.choice(ks, p=_small_k_bias(len(ks))))
        order = [first_k] + [k for k in ks if k != first_k]
        for k in order:
            for attempt in range(6):
                noise = 0.02 + 0.04 * attempt
                child = self._greedy(parent, targets, weights, avoid, k, rng, noise)
                if child is not None and child.hash not in taken:
                    return child, k
        raise ValueError(f"no valid new child within {lo}-{hi} voxel edits of the parent")

    def _greedy(
        self,
        parent: Body,
        targets: Mapping[str, float],
        weights: Mapping[str, float],
        avoid: list[dict[str, float]],
        k: int,
        rng: np.random.Generator,
        noise: float,
    ) -> Body | None:
        g = parent.grid.astype(np.int8).copy()
        n_rows, n_cols = g.shape
        edited: set[tuple[int, int]] = set()
        for _ in range(k):
            cand = [
                (r, c, v)
                for r in range(n_rows)
                for c in range(n_cols)
                if (r, c) not in edited
                for v in range(5)
                if v != g[r, c]
            ]
            if len(cand) > self.max_candidates:
                pick = rng.choice(len(cand), size=self.max_candidates, replace=False)
                cand = [cand[i] for i in pick]
            scored = []
            for r, c, v in cand:
                old = g[r, c]
                g[r, c] = v
                d = body_descriptors(g)
                s = target_distance(d, targets, weights)
                for av in avoid:
                    s += 0.5 * max(0.0, 0.15 - target_distance(d, av))
                g[r, c] = old
                scored.append((s + noise * float(rng.random()), r, c, v))
            scored.sort()
            for _, r, c, v in scored:
                old = g[r, c]
                g[r, c] = v
                if is_valid(Body(g)):
                    edited.add((r, c))
                    break
                g[r, c] = old
            else:
                return None
        return Body(g)

    # ----- attribute ------------------------------------------------------------------------------
    def _op_attribute(self, ctx: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
        skills = [(s.get("skill_id"), *_skill_targets(s)) for s in ctx.get("skills") or []]
        skills = [(sid, t, w) for sid, t, w in skills if sid and t]
        out = []
        for i, design in enumerate(ctx.get("designs") or []):
            local_index = design.get("local_index", i)
            d = body_descriptors(Body.from_list(design["body"]))
            best: tuple[float, str, dict[str, float]] | None = None
            for sid, t, w in skills:
                dist = target_distance(d, t, w)
                if best is None or dist < best[0]:
                    best = (dist, sid, t)
            if best is not None and best[0] <= self.attribute_threshold:
                dist, sid, t = best
                worst = max(t, key=lambda k: abs(d[k] - t[k]) / SCALE[k])
                reason = (
                    f"matches the {sid} archetype within tolerance (distance {dist:.2f}); "
                    f"largest deviation: {value_phrase(worst, d[worst])}"
                )
                out.append({"local_index": local_index, "skill_id": sid, "reason": reason})
            else:
                word = classify_structure(d)
                reason = (
                    f"looks like a {word} with {value_phrase('actuator_share', d['actuator_share'])}, "
                    "not a clear match for any skill archetype"
                )
                out.append({"local_index": local_index, "skill_id": None, "reason": reason})
        return {"assignments": out}

    # ----- add ------------------------------------------------------------------------------------
    def _op_add(self, ctx: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
        task = str(ctx.get("task", ""))
        high = [o for o in ctx.get("high") or [] if isinstance(o, Mapping) and o.get("body")]
        low = [o for o in ctx.get("low") or [] if isinstance(o, Mapping) and o.get("body")]
        existing = [s for s in ctx.get("existing") or [] if isinstance(s, Mapping)]
        cand = [
            (i, o, body_descriptors(Body.from_list(o["body"])))
            for i, o in enumerate(high)
            if float(o.get("gain") or 0.0) > 0
        ]
        low_d = [body_descriptors(Body.from_list(o["body"])) for o in low]

        def no_add(why: str, nearest: str | None = None, risk: str = "none", contrast: str = "") -> dict[str, Any]:
            return {
                "decision": {
                    "action": "no_add",
                    "inspired_obs_ids": [],
                    "skill": None,
                    "reasoning": {
                        "supporting_high_labels": [],
                        "contrast_signal": contrast or "none found",
                        "nearest_existing_skill": nearest,
                        "duplicate_risk": risk,
                        "why_add_or_no_add": why,
                    },
                }
            }

        if len(cand) < 2:
            return no_add(f"only {len(cand)} high design(s) with positive gain; need a recurring structure")
        words: dict[str, list[tuple[int, Mapping[str, Any], dict[str, float]]]] = {}
        for item in cand:
            words.setdefault(classify_structure(item[2]), []).append(item)
        word, group = max(words.items(), key=lambda kv: (len(kv[1]), -list(STRUCTURES).index(kv[0])))
        if len(group) < 2:
            return no_add("the positive-gain high designs share no common main structure")
        mean = {k: float(np.mean([g[2][k] for g in group])) for k in DESCRIPTORS}
        low_mean = {k: float(np.mean([d[k] for d in low_d])) for k in DESCRIPTORS} if low_d else None
        phrases = _pick_phrases(mean, low_mean, STRUCTURES[word].targets)
        contrast = _contrast_text(mean, low_mean)
        # duplicate check against existing skills: do the group's designs already fit one?
        nearest, nearest_dist = None, float("inf")
        for s in existing:
            t, w = _skill_targets(s)
            if not t:
                continue
            dist = target_distance(mean, t, w)
            same_word = structure_word((s.get("l1") or {}).get("structure"), (s.get("l1") or {}).get("condition"))
            if same_word == word:
                dist *= 0.5
            if dist < nearest_dist:
                nearest, nearest_dist = str(s.get("skill_id")), dist
        if nearest is not None and nearest_dist <= self.duplicate_threshold:
            return no_add(f"the recurring {word} is already covered by {nearest}", nearest, "high", contrast)
        existing_ids = {str(s.get("skill_id")) for s in existing}
        skill_id = _skill_id(word, phrases, existing_ids)
        if skill_id is None:
            return no_add(f"every short name for this {word} is taken by an existing skill", nearest, "high", contrast)
        condition = _condition(word, phrases)
        support_labels = [g[0] for g in group]
        obs_ids = [g[1].get("obs_id", g[0]) for g in group]
        return {
            "decision": {
                "action": "add",
                "inspired_obs_ids": obs_ids,
                "skill": {
                    "skill_id": skill_id,
                    "task_family": [task] if task else [],
                    "condition": condition,
                    "l1": {"structure": word, "condition": condition},
                    "l2": {"positive": [], "negative": [], "next_leaf_id_counter": 0},
                    "l3": {"observations": [], "next_obs_id_counter": 0},
                },
                "reasoning": {
                    "supporting_high_labels": support_labels,
                    "contrast_signal": contrast,
                    "nearest_existing_skill": nearest,
                    "duplicate_risk": "low"
                    if nearest is not None and nearest_dist <= 2 * self.duplicate_threshold
                    else "none",
                    "why_add_or_no_add": (
                        f"{len(group)} of {len(cand)} positive-gain high designs share the {word} "
                        "structure that no existing skill describes"
                    ),
                },
            }
        }

    # ----- diagnose -------------------------------------------------------------------------------
    def _op_diagnose(self, ctx: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
        leaves = [lf for lf in ctx.get("leaves") or [] if isinstance(lf, Mapping) and lf.get("leaf_id")]
        gen_mean = float(ctx.get("gen_mean") or 0.0)
        gen_p25 = float(ctx.get("gen_p25") or 0.0)
        assignments: list[dict[str, Any]] = []
        new: dict[tuple[str, str], list[tuple[int, str]]] = {}
        for obs in ctx.get("unassigned") or []:
            obs_id = obs["obs_id"]
            gain = float(obs.get("gain") or 0.0)
            if not obs.get("parent_body"):
                assignments.append({"obs_id": obs_id, "decision": "no_leaf"})
                continue
            cd = body_descriptors(Body.from_list(obs["body"]))
            pd = body_descriptors(Body.from_list(obs["parent_body"]))
            change = _main_change(pd, cd)
            parent_fit = float(obs.get("fitness") or 0.0) - gain
            neg_thr = max(0.05, 0.1 * abs(parent_fit), gen_mean - gen_p25)
            if change is None or not (gain > 0 or gain < -neg_thr):
                assignments.append({"obs_id": obs_id, "decision": "no_leaf"})
                continue
            polarity = "positive" if gain > 0 else "negative"
            desc, sign = change
            claim = CHANGES[(desc, sign)][0]
            match = _matching_leaf(leaves, polarity, desc, sign, pd, cd)
            if match is not None:
                assignments.append(
                    {
                        "obs_id": obs_id,
                        "decision": "match_existing",
                        "leaf_id": match,
                        "description_update": {"mode": None, "text": None},
                    }
                )
                continue
            new.setdefault((polarity, claim), []).append((obs_id, _leaf_description(desc, sign, polarity, cd)))
        standalone = []
        for (polarity, claim), members in new.items():
            if len(members) >= 2:  # a shared, not-yet-captured sub-pattern: one standalone leaf
                standalone.append(
                    {
                        "polarity": polarity,
                        "claim": claim,
                        "description": members[0][1],
                        "supporting_obs_ids": [m[0] for m in members],
                    }
                )
            else:
                obs_id, text = members[0]
                assignments.append(
                    {
                        "obs_id": obs_id,
                        "decision": "new_leaf",
                        "polarity": polarity,
                        "claim": claim,
                        "description": text,
                    }
                )
        return {"leaf_assignments": assignments, "standalone_new_leaves": standalone}

    # ----- merge ----------------------------------------------------------------------------------
    def _op_merge(self, ctx: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
        skills = [s for s in ctx.get("skills") or [] if isinstance(s, Mapping) and s.get("skill_id")]
        info = []
        for s in skills:
            l1 = s.get("l1") or {}
            word = structure_word(l1.get("structure"), l1.get("condition"))
            targets = text_targets(l1.get("condition"), l1.get("structure"))
            fam = {str(f) for f in s.get("task_family") or []}
            info.append((str(s["skill_id"]), word, targets, fam))
        clusters: list[list[int]] = []
        for i, (_, word, targets, fam) in enumerate(info):
            if word is None or not targets:
                continue
            for cl in clusters:
                _, w0, t0, f0 = info[cl[0]]
                if w0 == word and (not fam or not f0 or fam & f0) and _target_gap(targets, t0) <= self.merge_threshold:
                    cl.append(i)
                    break
            else:
                clusters.append([i])
        out = []
        for cl in clusters:
            if len(cl) < 2:
                continue
            ids = [info[i][0] for i in cl]
            label = ids[0] if SNAKE_CASE.match(ids[0]) and len(ids[0].split("_")) <= 3 else f"merged_{info[cl[0]][1]}"
            out.append(
                {
                    "group_label": label,
                    "skill_ids": ids,
                    "reason": f"all describe the same {info[cl[0]][1]} archetype with matching traits",
                }
            )
        return {"clusters": out}


# ----- helpers -------------------------------------------------------------------------------------
def _small_k_bias(m: int) -> np.ndarray:
    """Probabilities over m edit counts, favouring small edits (keep what works)."""
    p = 1.0 / np.arange(1, m + 1)
    return p / p.sum()


def _leaf_targets(leaf: Mapping[str, Any], parent_d: Mapping[str, float]) -> dict[str, float]:
    """Targets a leaf names: its claim's change applied to the parent, plus phrase targets of its text."""
    claim = str(leaf.get("claim") or "")
    out: dict[str, float] = {}
    key = CHANGE_BY_CLAIM.get(claim)
    if key is not None:
        desc, sign = key
        hi = 8.0 if desc == "feet" else 1.0
        out[desc] = float(np.clip(parent_d[desc] + sign * LEAF_STEP[desc], 0.0, hi))
    text = f"{claim.replace('_', ' ')}. {leaf.get('description') or ''}"
    for k, v in text_targets(text).items():
        out.setdefault(k, v)
    return out


def _skill_targets(skill: Mapping[str, Any]) -> tuple[dict[str, float], dict[str, float]]:
    """Targets and weights of a skill: L1 at weight 1, its top positive leaves' phrases at 0.5."""
    l1 = skill.get("l1") or {}
    if not isinstance(l1, Mapping):
        l1 = {}
    targets = text_targets(l1.get("condition") or skill.get("condition"), l1.get("structure"))
    weights = dict.fromkeys(targets, 1.0)
    for lf in skill.get("top_positive_leaves") or []:
        text = lf.get("description") if isinstance(lf, Mapping) else str(lf)
        for k, v in text_targets(str(text or "")).items():
            if k not in targets:
                targets[k], weights[k] = v, 0.5
    return targets, weights


def _target_gap(a: Mapping[str, float], b: Mapping[str, float]) -> float:
    """Mean scaled difference of two target sets; a descriptor only one of them names counts 0.5."""
    keys = set(a) | set(b)
    if not keys:
        return 0.0
    return math.fsum(abs(a[k] - b[k]) / SCALE[k] if k in a and k in b else 0.5 for k in keys) / len(keys)


def _pick_phrases(
    mean: Mapping[str, float], low: Mapping[str, float] | None, base_targets: Mapping[str, float]
) -> list[Phrase]:
    """Up to three phrases the high group fits and (when given) the low group fits less well."""
    scored = []
    for ph in PHRASES:
        if any(k in base_targets for k in ph.targets):
            continue
        fit = target_distance(mean, ph.targets)
        if fit > 0.1:
            continue
        gain = (target_distance(low, ph.targets) - fit) if low is not None else 0.1 - fit
        scored.append((gain - 0.3 * fit, ph))
    scored.sort(key=lambda x: -x[0])
    chosen: list[Phrase] = []
    used: set[str] = set()
    for score, ph in scored:
        if score <= 0 and chosen:
            break
        if used & set(ph.targets):
            continue
        chosen.append(ph)
        used |= set(ph.targets)
        if len(chosen) == 3:
            break
    return chosen


def _condition(word: str, phrases: list[Phrase]) -> str:
    """A 10-25 word L1 condition: the structure base, qualified by the phrases."""
    base = STRUCTURES[word].base
    adjectives = [p.text for p in phrases if p.is_adjective]
    clauses = [p.text for p in phrases if not p.is_adjective]
    text = " ".join([", ".join(adjectives[:2]), base]).strip()
    if clauses:
        text += ", " + " and ".join(clauses[:2])
    words = text.split()
    if len(words) > 25:
        text = " ".join(words[:25]).rstrip(",")
    elif len(words) < 10:
        text += " as one connected load-bearing body"
    return text


def _skill_id(word: str, phrases: list[Phrase], taken: set[str]) -> str | None:
    tokens = [p.token for p in phrases]
    options = [f"{t}_{word}" for t in tokens] + [f"{a}_{b}_{word}" for a in tokens for b in tokens if a != b]
    options.append(word)
    for opt in options:
        if opt not in taken and len(opt.split("_")) <= 3:
            return opt
    return None


def _contrast_text(mean: Mapping[str, float], low: Mapping[str, float] | None) -> str:
    if low is None:
        return "no low-fitness designs to contrast with"
    diffs = sorted(((abs(mean[k] - low[k]) / CLEAR_CHANGE[k], k) for k in DESCRIPTORS), reverse=True)[:2]
    parts = [f"{value_phrase(k, mean[k])} in high designs versus {value_phrase(k, low[k])} in low ones"
             for _, k in diffs]
    return "; ".join(parts)


def _main_change(pd: Mapping[str, float], cd: Mapping[str, float]) -> tuple[str, int] | None:
    """The descriptor that changed most (relative to its clear-change size), if the change is clear."""
    z, desc = max((abs(cd[k] - pd[k]) / CLEAR_CHANGE[k], k) for k in DESCRIPTORS)
    if z < 1.0:
        return None
    return desc, (1 if cd[desc] > pd[desc] else -1)


def _matching_leaf(
    leaves: Iterable[Mapping[str, Any]],
    polarity: str,
    desc: str,
    sign: int,
    pd: Mapping[str, float],
    cd: Mapping[str, float],
) -> str | None:
    """An existing leaf of the same polarity describing the same change, else None."""
    for lf in leaves:
        if not str(lf.get("polarity", "")).startswith(polarity[:3]):
            continue
        key = CHANGE_BY_CLAIM.get(str(lf.get("claim") or ""))
        if key is not None:
            if key == (desc, sign):
                return str(lf["leaf_id"])
            continue
        t = text_targets(f"{lf.get('claim') or ''} {lf.get('description') or ''}".replace("_", " "))
        if desc in t and abs(cd[desc] - t[desc]) < abs(pd[desc] - t[desc]):
            return str(lf["leaf_id"])
    return None


def _leaf_description(desc: str, sign: int, polarity: str, cd: Mapping[str, float]) -> str:
    action = CHANGES[(desc, sign)][1]
    if polarity == "positive":
        return f"{action.capitalize()} improved fitness; the improved child has {value_phrase(desc, cd[desc])}."
    return f"{action.capitalize()} clearly hurt fitness; avoid reaching {value_phrase(desc, cd[desc])}."


def _propose_reason(
    k: int, direction: str, pd: Mapping[str, float], cd: Mapping[str, float], targets: Mapping[str, float]
) -> str:
    keys = [key for key in targets if value_word(key, cd[key]) != value_word(key, pd[key])] or [
        max(DESCRIPTORS, key=lambda x: abs(cd[x] - pd[x]) / CLEAR_CHANGE[x])
    ]
    changes = ", ".join(change_phrase(key, pd[key], cd[key]) for key in keys[:3])
    return f"Changed {k} voxel(s), {direction}: {changes}."


# ----- cold-start templates ------------------------------------------------------------------------
_TEMPLATE_WORDS = ("crawler", "arch", "tripod", "column", "beam", "frame", "wedge", "tail", "shell", "fork")


def _template(word: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """A random instance of a structure word on an (n, n) grid (materials drawn by region)."""
    m = np.zeros((n, n), dtype=bool)
    t = max(1, n // 5)
    half = max(1, n // 2)
    if word == "crawler":
        m[n - max(2, half) :, :] = True
    elif word == "arch":
        m[: t + 1, :] = True
        m[:, :t] = True
        m[:, n - t :] = True
    elif word == "tripod":
        m[: t + 1, :] = True
        mid = (n - t) // 2
        for c0 in (0, mid, n - t):
            m[:, c0 : c0 + t] = True
    elif word == "column":
        w = max(2, n // 2 - (n % 2 == 0 and n > 4))
        c0 = (n - w) // 2
        m[:, c0 : c0 + w] = True
    elif word == "beam":
        m[n - (t + 1) :, :] = True
    elif word == "frame":
        m[:t, :] = m[-t:, :] = True
        m[:, :t] = m[:, -t:] = True
    elif word == "wedge":
        for c in range(n):
            m[n - (c + 1) :, c] = True
    elif word == "tail":
        c0 = n // 3
        m[n // 3 :, c0:] = True
        m[n - t :, :c0] = True
    elif word == "shell":
        m[:, :] = True
    elif word == "fork":
        m[:half, :] = True
        m[:, :t] = m[:, -t:] = True
    else:  # pragma: no cover - _TEMPLATE_WORDS lists the words
        raise ValueError(f"no template for {word!r}")
    if word in {"arch", "tripod", "crawler", "beam", "column", "wedge", "tail"} and rng.random() < 0.5:
        # optional thinning for variety: drop one random cell if the body stays connected
        cells = np.argwhere(m)
        r, c = cells[int(rng.integers(len(cells)))]
        trial = m.copy()
        trial[r, c] = False
        if is_valid(Body(np.where(trial, 3, 0))):
            m = trial
    rows = np.arange(n)[:, None] * np.ones((1, n))
    lower = rows >= n / 2
    p_low = np.array([0.15, 0.15, 0.3, 0.4])
    p_up = np.array([0.35, 0.3, 0.2, 0.15])
    if word == "shell":
        p_low = p_up = np.array([0.3, 0.3, 0.2, 0.2])
    draws_low = rng.choice([1, 2, 3, 4], size=(n, n), p=p_low)
    draws_up = rng.choice([1, 2, 3, 4], size=(n, n), p=p_up)
    g = np.where(m, np.where(lower, draws_low, draws_up), 0).astype(np.int8)
    if not np.isin(g, (3, 4)).any():
        cells = np.argwhere(m)
        r, c = cells[int(rng.integers(len(cells)))]
        g[r, c] = 4
    return g


__all__ = [
    "CHANGES",
    "DESCRIPTORS",
    "OFFLINE_LABEL",
    "PHRASES",
    "STRUCTURES",
    "OfflineBackend",
    "body_descriptors",
    "classify_structure",
    "structure_word",
    "target_distance",
    "text_targets",
]
