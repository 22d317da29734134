"""The Auto-Robotist agent as an ask/tell searcher (paper §3, Appendix A/B).

Per generation (defaults from Appendix B):

``ask``
  - cold start (generation 0): one ``propose_init`` call asks for ``pop_size`` diverse designs;
    whatever the answer does not deliver (missing, invalid, duplicate) is filled by random sampling;
  - afterwards: ``path_a`` = 15 skill-conditioned LLM mutations (Path A) spread over the ``elite_k`` =
    5 best bodies so far, one ``propose`` call per elite parent, one sampled skill per slot (weights
    of eq. 1); ``pop_size − path_a`` = 10 GA mutations of elite parents (Path B).  Every child is
    validated; local unambiguous problems are repaired; anything else (unparseable output, wrong
    shape, duplicate, missing slot, unknown skill) becomes a GA mutation of the same parent, with the
    reason recorded in the candidate's ``meta``.

``tell``
  - each evaluated child becomes an L3 observation (gain = child − parent fitness);
  - **Attribute**: one ``attribute`` call routes the generation's observations to at most one skill by
    L1, or to the unassigned pool; every child that targeted a rule updates that rule's running mean
    gain (eq. 2), wherever it is routed;
  - **Add**: at most one new L1 per generation from the top-6 / bottom-6 contrast of the generation's
    observations left in the unassigned pool (``add_evidence``), candidates with gain > 0 only; born
    with empty L2/L3;
  - **re-attribution** of the unassigned pool once it holds 30 unreviewed observations;
  - **Diagnose**: per skill with rule-free observations, one ``diagnose`` call (match / new positive or
    negative leaf / no_leaf, reconsidered up to 3 times; standalone leaves need ≥ 2 observations;
    rule text with coordinates or row/column indices is rejected);
  - **Merge**: one ``merge`` call per task family with ≥ 2 skills.

The LLM backend is injected; this module never builds a client.  What it may see under the
ablations is decided by :func:`visible_context`.  When the backend is unavailable (circuit open,
budget spent) every Path A slot degrades to a GA mutation and a loud warning is printed once; the run
goes on (``on_llm_failure="degrade"``, marked by ``report.fallback``) or stops before its next
generation (``"stop"``).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from autorobotist.design.body import Body
from autorobotist.design.ops import MAX_ATTEMPTS, MUTATION_RATE, MutationFailed, mutate, sample_new_body
from autorobotist.llm.base import LLMBackend
from autorobotist.search.base import (
    Candidate,
    Evaluated,
    Searcher,
    SearchExhausted,
    SearchHalted,
    restore_rng,
    rng_state,
)
from autorobotist.search.profiles import PRIOR_ONLY_COUNTS, PROFILES
from autorobotist.skills import parse as P
from autorobotist.skills.fit import fit_context, prompt_budget
from autorobotist.skills.library import RuleSwitches, SkillLibrary
from autorobotist.skills.prompts import PROMPT_SETS, render_operation

ADD_EVIDENCE = ("pool", "generation")
ATTRIBUTE_ANSWER_TOKENS = 48
"""Answer tokens one design of an ``attribute`` call is allowed when a run fits its calls to a context
(``{"local_index", "skill_id", "reason"}`` with a one-sentence reason)."""
ON_LLM_FAILURE = ("degrade", "stop")
UNAVAILABLE_FALLBACK = "LLM backend unavailable"
"""``meta.fallback`` of a Path A slot filled by GA because the backend had become unavailable."""
SKIPPED_CALL = "LLM backend unavailable: call skipped"
"""Audit reason of a call not made because the backend is unavailable (and does not half-open)."""


class LLMUnavailableStop(SearchHalted):
    """``on_llm_failure="stop"``: the backend became unavailable, so the run stops instead of degrading."""


def visible_context(operation: str, context: dict[str, Any], config: AgentConfig) -> dict[str, Any]:
    """What a backend may see of ``context`` under the run's ablations: the one place that decides it.

    The agent renders the prompt from the returned context, sends both to the backend (a language
    model reads the prompt, the offline heuristic reads the context) and the records keep the prompt,
    so a part hidden here is absent from all three.

    - A4 (``no_l2l3``): ``propose`` slots carry no L2 leaves and the exact-parent history is empty;
      the imported skills of a transfer run's ``propose_init`` carry no leaves either.
    - A1 (``no_diagnose``), A2 (``no_merge``), A3 (``pure_llm``) hide nothing from a prompt: they remove
      whole calls (diagnose, merge) or GA slots, which :class:`AutoRobotist` never makes.
    """
    ctx = dict(context)
    if config.no_l2l3 and operation == "propose":
        ctx["slots"] = [{**s, "leaves": []} for s in ctx.get("slots") or []]
        ctx["history"] = []
    if config.no_l2l3 and operation == "propose_init" and ctx.get("skills"):
        ctx["skills"] = [{**s, "leaves": []} for s in ctx["skills"]]
    return ctx


@dataclass
class AgentConfig:
    """The agent's hyperparameters (paper Appendix B defaults) and ablation switches (Appendix C)."""

    size: int = 5
    """Grid side n."""
    pop_size: int = 25
    """Designs per generation."""
    path_a: int = 15
    """Skill-conditioned LLM slots per generation (the rest are GA mutations)."""
    elite_k: int = 5
    """Elite pool size: the parents of Path A and Path B."""
    mutation_range: tuple[int, int] | None = None
    """Voxels an LLM mutation should change; None = (1, 3) at 5×5 and (1, 10) at 10×10."""
    temperature: float = 1.0
    """LLM sampling temperature."""
    model: str | None = None
    """Model name sent with each request (None: the backend's default)."""
    delta_max: float = 2.0
    """Saturation cap δ_max of the skill weight (eq. 1)."""
    reattribution_threshold: int = 30
    """Unassigned-pool size that triggers re-attribution."""
    add_contrast: int = 6
    """Top-k / bottom-k designs shown to Add."""
    history_limit: int | None = 12
    """Exact-parent history entries shown per parent (most recent first); None: all of them (the paper's block
    has no cap)."""
    diagnose_limit: int = 12
    """Rule-free observations per Diagnose call (the rest wait for the next generation)."""
    no_diagnose: bool = False
    """Ablation A1: skip Diagnose (L2 rules never form or update)."""
    no_merge: bool = False
    """Ablation A2: skip Merge."""
    pure_llm: bool = False
    """Ablation A3: all slots are Path A (no GA mutations)."""
    no_l2l3: bool = False
    """Ablation A4: propose prompts without L2 rules and L3 evidence (history)."""
    prior_only_generations: int = 5
    """Transfer: generations that retrieve only imported skills."""
    elite_inject: int = 5
    """Transfer: source elite bodies shown as references / injected."""
    reference: bool = False
    """Transfer: show source elites in the propose prompt."""
    mutation_rate: float = MUTATION_RATE
    """Path B / fallback GA mutation rate."""
    add_evidence: str = "pool"
    """What Add reads: ``pool`` (default, §3.5: this generation's observations that Attribute left in the
    unassigned pool) or ``generation`` (all of this generation's observations, attributed ones included)."""
    on_llm_failure: str = "degrade"
    """When the backend becomes unavailable: ``degrade`` (Path A slots become GA mutations, the run goes
    on and is marked) or ``stop`` (the run stops before its next generation; resuming retries the backend)."""
    prompts: str | None = None
    """Folder of the researcher's own prompt templates (``<name>.txt``); None: the package's templates."""
    llm_context: int | None = None
    """Context window of the model in tokens (from the endpoint's preflight or ``--llm-context``); a prompt
    that would leave too little room for its answer is shortened (:mod:`autorobotist.skills.fit`).
    None: prompts are sent whole."""
    profile: str | None = None
    """The agent profile (:mod:`autorobotist.search.profiles`: ``paper`` or ``auto+``) the switches below were
    resolved from when the run was configured (:func:`~autorobotist.search.profiles.apply_profile`); recorded
    with the run.  None: a configuration without one, which runs with these defaults (``auto+``'s values)."""
    prompt_set: str = "project"
    """Shipped prompt templates (:data:`~autorobotist.skills.prompts.PROMPT_SETS`): ``project`` (this project's
    wording) or ``paper`` (Appendix A verbatim); ``prompts`` files override single templates of it."""
    contested_rules: bool = True
    """List a rule whose running mean gain has the sign against its polarity (support ≥ 5) apart as
    *contested* (propose prompts, Diagnose's leaf list, not a top positive leaf, audit events).  False (the
    paper): every rule is shown with its stated polarity."""
    fold_claims: bool = True
    """Fold a claim one skill holds as both a positive and a negative rule into one rule (after Diagnose, a
    Merge, an import).  False (the paper: rule-conflict resolution is future work): both rules stay."""
    fold_duplicates: bool = False
    """Fold the copies of one rule (same claim, same polarity) that a Merge, Diagnose or an import leaves in one
    skill into one rule with their pooled evidence.  False (the paper: Merge preserves the absorbed skills'
    rules): every copy stays, each with its own support and running mean."""
    transfer_init_context: bool = True
    """A transfer run's cold-start ``propose_init`` shows the transfer block, the imported skills (L1, L2) and,
    with ``reference``, the source elites.  False (the paper's cold-start template): task, legend and schema only."""
    prior_only_counts: str = "generations"
    """What ``prior_only_generations`` (K) counts: ``generations`` (generation 0, which has no Propose, counts:
    Propose generations 1..K-1 are prior-only) or ``propose`` (the paper: Propose generations 1..K)."""

    def rule_switches(self) -> RuleSwitches:
        """The library's rule switches of this configuration."""
        return RuleSwitches(self.contested_rules, self.fold_claims, self.fold_duplicates)

    def __post_init__(self) -> None:
        if self.mutation_range is None:
            self.mutation_range = (1, 3) if self.size <= 5 else (1, 10)
        self.mutation_range = (int(self.mutation_range[0]), int(self.mutation_range[1]))
        if not 0 <= self.path_a <= self.pop_size:
            raise ValueError(f"path_a must be in 0..pop_size ({self.pop_size}), got {self.path_a}")
        if self.elite_k < 1:
            raise ValueError(f"elite_k must be >= 1, got {self.elite_k}")
        if self.add_evidence not in ADD_EVIDENCE:
            raise ValueError(f"add_evidence must be one of {list(ADD_EVIDENCE)}, got {self.add_evidence!r}")
        if self.on_llm_failure not in ON_LLM_FAILURE:
            raise ValueError(f"on_llm_failure must be one of {list(ON_LLM_FAILURE)}, got {self.on_llm_failure!r}")
        for name, known in (("profile", (*PROFILES, None)), ("prompt_set", PROMPT_SETS),
                            ("prior_only_counts", PRIOR_ONLY_COUNTS)):
            if getattr(self, name) not in known:
                raise ValueError(f"{name} must be one of {[k for k in known if k is not None]}, "
                                 f"got {getattr(self, name)!r}")


#: Fields a stored searcher state holds only when they differ from these defaults, so the state of a run
#: configured without them stays what it always was.
STATE_DEFAULTS: dict[str, Any] = {"llm_context": None, "profile": None, "prompt_set": "project",
                                  "contested_rules": True, "fold_claims": True, "fold_duplicates": False,
                                  "transfer_init_context": True,
                                  "prior_only_counts": "generations"}


@dataclass
class Transfer:
    """Cross-scale / same-scale transfer context (paper §3.6)."""

    source_exp: str
    source_grid: int
    elites: list[dict[str, Any]] = field(default_factory=list)
    """The source run's best bodies: ``{"body", "fitness"}``."""


class AutoRobotist(Searcher):
    """The skill-library agent. ``llm`` is any :class:`autorobotist.llm.LLMBackend`."""

    name = "auto"

    def __init__(self, config: AgentConfig, budget: int, rng: np.random.Generator, llm: LLMBackend, task: str,
                 task_desc: str = "", library: SkillLibrary | None = None, transfer: Transfer | None = None,
                 warn: Callable[[str], None] | None = None):
        super().__init__(budget)
        self.config = config
        self.rng = rng
        self.llm = llm
        self.task = task
        self.task_desc = task_desc or task
        self.library = library or SkillLibrary()
        self._library_switches()
        self.transfer = transfer
        self.warn = warn or (lambda msg: print(f"WARNING: {msg}", file=sys.stderr))
        self.archive: dict[str, dict[str, Any]] = {}
        self.seen: set[str] = set()
        self.history: dict[str, list[dict[str, Any]]] = {}
        self.prompts_shortened: dict[str, dict[str, int]] = {}
        """Per operation: ``prompts`` shortened to fit ``llm_context`` and the items removed per step
        (:mod:`autorobotist.skills.fit`), ``split_calls`` (Attribute calls over parts of a design list) and
        ``still_too_long`` (prompts that did not fit even then)."""
        self.degraded = False
        self.llm_calls: dict[str, int] = {}
        self.observers: list[Any] = []
        """Loop observers the run adds beside its own (the library snapshots of a stored run)."""
        self.templates: Any = None
        """The run's :class:`~autorobotist.skills.prompts.TemplateSet` (None: the package's)."""

    def _library_switches(self) -> None:
        """The library's contested-rule and rule-folding switches follow the config."""
        self.library.switches = self.config.rule_switches()

    # ----- LLM plumbing -------------------------------------------------------------------
    def _call(self, operation: str, context: dict[str, Any]) -> str | None:
        """Render, send, and return the answer text (None when the backend failed or is down).

        A backend whose circuit half-opens (``llm.half_open``: the openai backend) is called even while it
        reports itself unavailable: it counts the refused calls of its cool-down and lets a trial through,
        and a working answer ends the degraded state.  Any other unavailable backend is not called again.
        Every failed or skipped call is in the audit (``rejected`` with ``op``), so failed library upkeep is
        counted per operation (:func:`autorobotist.report.fallback.upkeep_failures`)."""
        from autorobotist.llm.base import LLMRequest

        if not self.llm.available and not self.llm.half_open:
            self._degrade()
            self.library.note_rejections(operation, [SKIPPED_CALL], self.generation)
            return None
        context, prompt = self._render(operation, visible_context(operation, context, self.config))
        params: dict[str, Any] = {"temperature": self.config.temperature}
        if self.config.model:
            params["model"] = self.config.model
        return self._answer(operation, self.llm.complete(LLMRequest(operation, prompt, context, params)))

    def _render(self, operation: str, context: dict[str, Any]) -> tuple[dict[str, Any], str]:
        """The context and prompt sent for ``operation``: shortened to fit ``llm_context`` when the run has
        one (:mod:`autorobotist.skills.fit`; what was removed is counted in :attr:`prompts_shortened`)."""
        def render(ctx: Mapping[str, Any]) -> str:
            return render_operation(operation, ctx, no_l2l3=self.config.no_l2l3 and operation == "propose",
                                    templates=self.templates)

        if not self.config.llm_context:
            return context, render(context)
        fit = fit_context(operation, context, render, prompt_budget(self.config.llm_context))
        if fit.removed:
            counts = self.prompts_shortened.setdefault(operation, {})
            counts["prompts"] = counts.get("prompts", 0) + 1
            for what, n in fit.removed.items():
                counts[what] = counts.get(what, 0) + n
        if not fit.fits:
            counts = self.prompts_shortened.setdefault(operation, {})
            counts["still_too_long"] = counts.get("still_too_long", 0) + 1
        return fit.context, fit.prompt

    def _degrade(self) -> None:
        if not self.degraded:
            self.degraded = True
            again = "until it answers again" if self.llm.half_open else "for the rest of the run"
            self.warn(f"LLM backend {self.llm.label!r} is unavailable: Path A slots and library updates "
                      f"fall back to GA mutation {again}")
            self.library.note_rejections("llm", ["backend unavailable: degraded to GA path"], self.generation)

    def _call_batch(self, operation: str, contexts: list[dict[str, Any]]) -> list[Any]:
        """Render the independent ``contexts`` and send them as one batch (``LLMBackend.complete_many``,
        which may answer them concurrently): one response per context, in context order, or None for a
        request never sent because the backend is (or became, during the batch) unavailable.  The caller
        hands each response to :meth:`_answer` (None: to :meth:`_call`, which degrades) in that order,
        so the bookkeeping is that of one call after the other."""
        from autorobotist.llm.base import ERR_UNAVAILABLE, LLMRequest

        if not self.llm.available:
            return [None] * len(contexts)
        params: dict[str, Any] = {"temperature": self.config.temperature}
        if self.config.model:
            params["model"] = self.config.model
        reqs = []
        for ctx in contexts:
            ctx, prompt = self._render(operation, visible_context(operation, ctx, self.config))
            reqs.append(LLMRequest(operation, prompt, ctx, dict(params)))
        return [None if resp.error_kind == ERR_UNAVAILABLE and resp.attempts == 0 and not self.llm.available
                else resp for resp in self.llm.complete_many(reqs)]

    def _answer(self, operation: str, resp: Any) -> str | None:
        """The text of a response (None when it failed), counted and noted; an unavailable backend degrades
        the agent, a working answer ends a degraded state (:meth:`_call` and the batch path alike)."""
        from autorobotist.llm.base import ERR_UNAVAILABLE

        self.llm_calls[operation] = self.llm_calls.get(operation, 0) + 1
        if resp.error:
            if resp.error_kind == ERR_UNAVAILABLE:
                self._degrade()
            self.library.note_rejections(operation, [f"LLM error: {resp.error}"], self.generation)
            return None
        if self.degraded:
            self.degraded = False
            self.warn(f"LLM backend {self.llm.label!r} answers again: Path A and library updates resume")
            self.library.note_rejections("llm", ["backend answers again: degraded state ended"], self.generation)
        return resp.text

    # ----- helpers ------------------------------------------------------------------------
    def _remaining(self) -> int:
        return self.budget - self.evaluations

    def elites(self) -> list[dict[str, Any]]:
        """The ``elite_k`` best evaluated bodies (ties: earlier evaluation first)."""
        ok = [r for r in self.archive.values() if r["fitness"] is not None]
        ok.sort(key=lambda r: (-r["fitness"], r["eval_index"]))
        return ok[: self.config.elite_k]

    def _ga_child(self, parent: dict[str, Any], meta: dict[str, Any], origin: str) -> Candidate:
        pbody = Body.from_list(parent["body"])
        for rate in (self.config.mutation_rate, 0.2, 0.35, 0.5):
            try:
                child = mutate(pbody, self.rng, rate, MAX_ATTEMPTS, exclude=self.seen)
            except MutationFailed:
                continue
            self.seen.add(child.hash)
            return Candidate(child, parent["hash"], origin, {**meta, "mutation_rate": rate})
        raise SearchExhausted(f"no new feasible mutation of elite {parent['hash']} even at rate 0.5")

    def _skills(self) -> list[Any]:
        """The skills propose slots are sampled from (and a transfer's cold start shows): during a transfer
        run's first ``prior_only_generations`` only the imported ones (§3.6 restricts *sampling* to the prior)."""
        done = self.generation if self.config.prior_only_counts == "generations" else self.generation - 1
        prior_only = self.transfer is not None and done < self.config.prior_only_generations
        return self.library.retrieve(self.task, self.config.size, imported_only=prior_only)

    def _slot_view(self, skill: Any, slot_index: int) -> dict[str, Any]:
        """``skill`` as a propose slot (or a transfer cold start) shows it, contested rules marked when the run
        lists them apart (``contested_rules``)."""
        return skill.slot_view(slot_index, contested=self.config.contested_rules)

    def _routable_skills(self) -> list[Any]:
        """The skills Attribute and re-attribution route among: every skill of the task, native ones formed in
        the prior-only window included, so they gather evidence from their birth."""
        return self.library.retrieve(self.task, self.config.size)

    # ----- ask ----------------------------------------------------------------------------
    def ask(self) -> list[Candidate]:
        if self.done:
            return []
        if self.config.on_llm_failure == "stop" and (self.degraded or not self.llm.available):
            raise LLMUnavailableStop(f"LLM backend {self.llm.label!r} is unavailable (on_llm_failure=stop): the run "
                                     f"stops before generation {self.generation}; resume it once the backend is back")
        n = min(self.config.pop_size, self._remaining())
        if not self.archive:
            return self._cold_start(n)
        elites = self.elites()
        if not elites:
            raise SearchExhausted("no successfully evaluated body to mutate: every evaluation failed")
        n_a = n if self.config.pure_llm else min(n, round(n * self.config.path_a / self.config.pop_size))
        out: list[Candidate] = []
        # Path A: slots round-robin over the elites, one propose call per parent
        per_parent: dict[int, list[int]] = {}
        for slot in range(n_a):
            per_parent.setdefault(slot % len(elites), []).append(slot)
        skills = self._skills()
        if self.llm.concurrency > 1 and len(per_parent) > 1:
            # the parents' calls are independent: draw every parent's skills, send the calls as one batch
            # (the backend may answer them concurrently), then use the answers in parent order
            prepared = [self._propose_context(elites[pi], len(slots), skills) for pi, slots in per_parent.items()]
            resps = self._call_batch("propose", [ctx for ctx, _ in prepared])
            for (pi, slots), (ctx, assigned), resp in zip(per_parent.items(), prepared, resps, strict=True):
                text = self._call("propose", ctx) if resp is None else self._answer("propose", resp)
                out += self._propose_children(elites[pi], len(slots), assigned, text, ctx)
        else:
            for pi, slots in per_parent.items():
                out += self._propose_for(elites[pi], len(slots), skills)
        # Path B: GA mutations of uniformly drawn elites
        for _ in range(n - n_a):
            parent = elites[int(self.rng.integers(len(elites)))]
            out.append(self._ga_child(parent, {"path": "B"}, "mutation"))
        return out

    def _cold_start(self, n: int) -> list[Candidate]:
        out: list[Candidate] = []
        if self.transfer is not None and self.transfer.source_grid == self.config.size and self.config.reference:
            # same-grid transfer with reference: the static elite-inject pool enters the first generation
            for e in self.transfer.elites[: min(self.config.elite_inject, n)]:
                b = Body.from_list(e["body"])
                if b.hash not in self.seen:
                    self.seen.add(b.hash)
                    out.append(Candidate(b, None, "inject", {"path": "init", "source_fitness": e["fitness"]}))
        n_llm = n - len(out)
        ctx: dict[str, Any] = {"task": self.task, "task_desc": self.task_desc, "grid_size": self.config.size,
                               "n_designs": n_llm}
        if self.transfer is not None and self.config.transfer_init_context:
            # transfer from generation 0: the first prompt already carries the transfer context, the
            # imported skills (L1 + L2) and, with reference, the source elites (§3.6)
            ctx.update(self._transfer_context())
            ctx["skills"] = [self._slot_view(s, i) for i, s in enumerate(self._skills())]
        text = self._call("propose_init", ctx) if n_llm > 0 else None
        reasons: list[str] = []
        if text is not None:
            try:
                res = P.vet_proposals(P.parse_propose_init(text, n_llm, self.config.size), self.config.size,
                                      self.seen)
                reasons = list(res.rejected)
                for d in res.designs:
                    self.seen.add(d.body.hash)
                    out.append(Candidate(d.body, None, "llm_init",
                                         {"path": "init", "slot": d.slot_index, "reasoning": d.reasoning[:500],
                                          "notes": _clipped(d.notes)}))
            except P.ParseError as exc:
                reasons = [f"propose_init answer unusable: {exc}"]
        elif n_llm > 0:
            reasons = ["no LLM answer"]
        if reasons:
            self.library.note_rejections("propose_init", reasons, self.generation)
        while len(out) < n:
            b = sample_new_body(self.config.size, self.rng, self.seen)
            out.append(Candidate(b, None, "init", {"path": "init", "fallback": "filled by random sampling"}))
        return out

    def _transfer_context(self) -> dict[str, Any]:
        """``transfer`` and ``reference_bodies`` of a transfer run's propose / propose_init context."""
        assert self.transfer is not None
        mode = "same_grid" if self.transfer.source_grid == self.config.size else "cross_grid"
        refs = self.transfer.elites[: self.config.elite_inject] if self.config.reference else []
        return {"transfer": {"mode": mode, "source_grid": self.transfer.source_grid,
                             "source_exp": self.transfer.source_exp},
                "reference_bodies": refs}

    def _propose_for(self, parent: dict[str, Any], n_slots: int, skills: list[Any]) -> list[Candidate]:
        ctx, assigned = self._propose_context(parent, n_slots, skills)
        return self._propose_children(parent, n_slots, assigned, self._call("propose", ctx), ctx)

    def _propose_context(self, parent: dict[str, Any], n_slots: int,
                         skills: list[Any]) -> tuple[dict[str, Any], list[Any]]:
        """The propose context of ``parent`` and its slots' sampled skills (None: no skill)."""
        assigned = self.library.sample(skills, self.rng, n_slots) if skills else [None] * n_slots
        slot_views = []
        for i, s in enumerate(assigned):
            slot_views.append(self._slot_view(s, i) if s is not None else
                              {"slot_index": i, "skill_id": None, "l1": None, "leaves": []})
        hist = list(reversed(self.history.get(parent["hash"], [])))
        if self.config.history_limit is not None:
            hist = hist[: self.config.history_limit]
        ctx: dict[str, Any] = {
            "task": self.task, "task_desc": self.task_desc, "grid_size": self.config.size, "n_designs": n_slots,
            "mutation_range": list(self.config.mutation_range), "parent_body": parent["body"],
            "parent_fitness": parent["fitness"], "slots": slot_views, "history": hist,
            "reference_bodies": [], "transfer": None,
        }
        if self.transfer is not None:
            ctx.update(self._transfer_context())
        return ctx, assigned

    def _propose_children(self, parent: dict[str, Any], n_slots: int, assigned: list[Any],
                          text: str | None, ctx: dict[str, Any]) -> list[Candidate]:
        """``parent``'s Path A children from the answer ``text`` (None: no answer) to the prompt built from
        ``ctx``; GA fills the rest."""
        pbody = Body.from_list(parent["body"])
        slot_skills = {i: (s.skill_id if s is not None else None) for i, s in enumerate(assigned)}
        results: dict[int, P.SlotResult] = {}
        failure = UNAVAILABLE_FALLBACK if self.degraded else "no LLM answer"
        # credit only what the prompt showed for each slot: its skill and the leaves listed for it (under A4
        # none, so a named leaf id is a guess)
        shown_leaves = {int(s["slot_index"]): {lf["leaf_id"] for lf in s["leaves"]}
                        for s in visible_context("propose", ctx, self.config)["slots"]}
        if text is not None:
            try:
                parsed = P.parse_propose(text, n_slots, self.config.size, self.library.known_leaves(), slot_skills,
                                         shown_leaves)
                vetted = P.vet_proposals(parsed, self.config.size, self.seen, parent["hash"])
                results = {s.slot_index: s for s in vetted.slots}
                if vetted.rejected:
                    self.library.note_rejections("propose", vetted.rejected, self.generation, parent=parent["hash"])
            except P.ParseError as exc:
                failure = f"propose answer unusable: {exc}"
                self.library.note_rejections("propose", [failure], self.generation, parent=parent["hash"])
        out: list[Candidate] = []
        for i in range(n_slots):
            base = {"path": "A", "slot": i, "assigned_skill": slot_skills[i]}
            r = results.get(i)
            if r is not None and r.design is not None:
                d = r.design
                self.seen.add(d.body.hash)
                out.append(Candidate(d.body, parent["hash"], "llm", {
                    **base, "skill": d.based_on_skill, "intended_leaf": d.intended_leaf_id,
                    "reasoning": d.reasoning[:500], "notes": _clipped(d.notes), "n_changed": len(pbody.diff(d.body)),
                    **({"refused_credit": d.refused_credit} if d.refused_credit else {}),
                }))
            else:
                reason = r.reason if r is not None and r.reason else failure
                out.append(self._ga_child(parent, {**base, "fallback": _clipped([reason])[0]}, "fallback"))
        return out

    # ----- tell ---------------------------------------------------------------------------
    def tell(self, results: list[Evaluated]) -> None:
        gen = self.generation
        lib = self.library
        new_obs = []
        for r in results:
            c = r.candidate
            h = c.body.hash
            self.seen.add(h)
            self.archive[h] = {"body": c.body.to_list(), "hash": h, "fitness": r.fitness, "parent": c.parent,
                               "eval_index": r.eval_index, "generation": gen, "origin": c.origin}
            parent = self.archive.get(c.parent) if c.parent else None
            if parent is not None:
                self.history.setdefault(c.parent, []).append({
                    "child_body": c.body.to_list(), "child_fitness": r.fitness,
                    "voxel_diff": [list(d) for d in Body.from_list(parent["body"]).diff(c.body)],
                })
            if not r.ok:
                lib.note_rejections("observe", [f"evaluation {r.eval_index} failed: {r.error}"], gen)
                continue
            path = c.meta.get("path", "B")
            obs = lib.new_observation(
                c.body, self.task, self.config.size, r.fitness,
                parent_body=parent["body"] if parent else None,
                parent_fitness=parent["fitness"] if parent else None,
                proposed_skill=c.meta.get("skill") if c.origin == "llm" else None,
                intended_leaf=c.meta.get("intended_leaf") if c.origin == "llm" else None,
                path=path if path in ("A", "B", "init") else "B", generation=gen, eval_index=r.eval_index,
                refused_credit=c.meta.get("refused_credit") if c.origin == "llm" else None,
            )
            new_obs.append(obs)
        self._attribute(new_obs, gen)
        self._add(new_obs, gen)
        if lib.reattribution_due(self.config.reattribution_threshold):
            self._reattribute(gen)
        if not self.config.no_diagnose:
            self._diagnose(new_obs, gen)
        if not self.config.no_merge:
            self._merge(gen)
        self.evaluations += len(results)
        self.generation += 1

    def _attribute(self, obs: list[Any], gen: int) -> None:
        lib = self.library
        skills = self._routable_skills()
        if not obs:
            return
        if not skills:
            for o in obs:
                lib.attribute(o, None)
            self._targeted_updates(obs)
            return
        res = self._classify(obs, skills, gen, "attribute")
        if res is not None:
            lib.note_rejections("attribute", res.rejected, gen)
        for i, o in enumerate(obs):
            lib.attribute(o, res.skill_for(i) if res is not None else None)
        self._targeted_updates(obs)

    def _targeted_updates(self, obs: list[Any]) -> None:
        """Eq. 2: every child that targeted a rule updates that rule's running mean, wherever Attribute
        routed it (§3.5: "if a child targeted a rule, its gain updates that rule's running mean").

        Off under A1 (no Diagnose: L2 rules never form or update)."""
        if self.config.no_diagnose:
            return
        lib = self.library
        for o in obs:
            if not (o.proposed_skill and o.intended_leaf) or o.proposed_skill not in lib.skills:
                continue
            skill = lib.skills[o.proposed_skill]
            if o.intended_leaf in skill.leaf_ids():
                lib.update_targeted_leaf(skill, o.intended_leaf, o)

    def _classify(self, obs: list[Any], skills: list[Any], gen: int, op: str) -> P.AttributeResult | None:
        """``attribute`` routing ``obs`` among ``skills``; None when there is no usable answer.

        One call, or, when the run has an ``llm_context`` the whole list does not fit (prompt and answer),
        consecutive parts of ``obs`` in one call each (:meth:`_attribute_parts`), their answers joined."""
        parts = self._attribute_parts(obs, skills)
        if len(parts) > 1:
            counts = self.prompts_shortened.setdefault("attribute", {})
            counts["split_calls"] = counts.get("split_calls", 0) + len(parts)
        joined: P.AttributeResult | None = None
        start = 0
        for part in parts:
            res = self._classify_one(part, skills, gen, op)
            if res is not None:
                joined = joined or P.AttributeResult({})
                joined.assignments.update({start + i: replace(a, local_index=start + i)
                                           for i, a in res.assignments.items()})
                joined.rejected += res.rejected
                joined.missing += [start + i for i in res.missing]
                joined.notes += res.notes
            start += len(part)
        return joined

    def _attribute_parts(self, obs: list[Any], skills: list[Any]) -> list[list[Any]]:
        """``obs`` whole, or cut into the fewest equal consecutive parts whose prompt fits the run's
        ``llm_context`` and whose answers (:data:`ATTRIBUTE_ANSWER_TOKENS` a design) fit what it leaves."""
        context = self.config.llm_context
        if not context or len(obs) <= 1:
            return [obs]
        from autorobotist.llm.base import estimate_tokens
        from autorobotist.skills.fit import answer_reserve

        briefs = [s.brief(contested=self.config.contested_rules) for s in skills]

        def tokens(part: list[Any]) -> int:
            ctx = {"skills": briefs, "designs": [{"local_index": i, "body": o.child_body} for i, o in enumerate(part)]}
            return estimate_tokens(render_operation("attribute", visible_context("attribute", ctx, self.config),
                                                    templates=self.templates))

        def fits(part: list[Any]) -> bool:
            return (len(part) * ATTRIBUTE_ANSWER_TOKENS <= answer_reserve(context)
                    and tokens(part) <= prompt_budget(context))

        whole = tokens(obs)
        least = max(1, -(-len(obs) * ATTRIBUTE_ANSWER_TOKENS // max(1, answer_reserve(context))),
                    -(-whole // max(1, prompt_budget(context))))
        for n_parts in range(least, len(obs) + 1):
            size = -(-len(obs) // n_parts)
            parts = [obs[i:i + size] for i in range(0, len(obs), size)]
            if all(fits(p) for p in parts):
                return parts
        return [[o] for o in obs]

    def _classify_one(self, obs: list[Any], skills: list[Any], gen: int, op: str) -> P.AttributeResult | None:
        """One ``attribute`` call routing ``obs`` among ``skills``; None when there is no usable answer."""
        ctx = {"skills": [s.brief(contested=self.config.contested_rules) for s in skills],
               "designs": [{"local_index": i, "body": o.child_body} for i, o in enumerate(obs)]}
        text = self._call("attribute", ctx)
        if text is None:
            return None
        try:
            return P.parse_attribute(text, len(obs), [s.skill_id for s in skills])
        except P.ParseError as exc:
            self.library.note_rejections(op, [f"attribute answer unusable: {exc}"], gen)
            return None

    def _add(self, obs: list[Any], gen: int) -> None:
        """Add from the top-k / bottom-k contrast of ``add_evidence``: the generation's pool observations
        (default, §3.5) or all of the generation's observations."""
        lib = self.library
        if self.config.add_evidence == "pool":
            pool = {o.obs_id for o in lib.unassigned}
            obs = [o for o in obs if o.obs_id in pool]
        ranked = sorted((o for o in obs if o.fitness is not None), key=lambda o: (-o.fitness, o.obs_id))
        candidates = [o for o in ranked if o.gain is not None and o.gain > 0]
        if not candidates:
            return
        k = self.config.add_contrast
        high = candidates[:k]
        low = [o for o in reversed(ranked) if o not in high][:k]
        existing = [s.brief(contested=self.config.contested_rules) for s in lib.retrieve(self.task)]
        ctx = {"task": self.task, "high": [o.view() for o in high], "low": [o.view() for o in low],
               "existing": existing}
        text = self._call("add", ctx)
        if text is None:
            return
        try:
            decision = P.parse_add(text, list(lib.skills), {o.obs_id: o.gain for o in high}, task=self.task)
        except P.ParseError as exc:
            lib.note_rejections("add", [f"add answer unusable: {exc}"], gen)
            return
        lib.apply_add(decision, gen)

    def _reattribute(self, gen: int) -> None:
        lib = self.library
        skills = self._routable_skills()
        if not skills or not lib.unassigned:
            return
        pool = list(lib.unassigned)
        res = self._classify(pool, skills, gen, "reattribute")
        if res is None:
            return
        lib.apply_reattribution({o.obs_id: res.skill_for(i) for i, o in enumerate(pool)}, gen)

    def _diagnose(self, new_obs: list[Any], gen: int) -> None:
        lib = self.library
        fits = [o.fitness for o in new_obs if o.fitness is not None]
        gen_mean = float(np.mean(fits)) if fits else 0.0
        gen_p25 = float(np.percentile(fits, 25)) if fits else 0.0
        new_ids = {o.obs_id for o in new_obs}
        for skill in list(lib.skills.values()):
            if skill.skill_id not in lib.skills:
                continue
            pending = skill.pending_observations()[: self.config.diagnose_limit]
            if not pending:
                continue
            ctx_obs = [o.view() for o in skill.observations if o.obs_id in new_ids and not o.pending][:12]
            ctx = {"skill_id": skill.skill_id, "l1_condition": skill.l1.condition,
                   "leaves": [lf.view(self.config.contested_rules) for lf in skill.leaves],
                   "unassigned": [o.view() for o in pending],
                   "context_obs": ctx_obs, "gen_mean": gen_mean, "gen_p25": gen_p25}
            text = self._call("diagnose", ctx)
            if text is None:
                continue
            try:
                parsed = P.parse_diagnose(text, [o.obs_id for o in pending], skill.leaf_ids(),
                                          [o["obs_id"] for o in ctx_obs],
                                          {o.obs_id: o.gain for o in skill.observations})
            except P.ParseError as exc:
                lib.note_rejections("diagnose", [f"diagnose answer unusable: {exc}"], gen, skill_id=skill.skill_id)
                continue
            lib.apply_diagnosis(skill.skill_id, parsed, gen)

    def _merge(self, gen: int) -> None:
        lib = self.library
        skills = lib.retrieve(self.task)
        if len(skills) < 2:
            return
        text = self._call("merge", {"skills": [s.family_view() for s in skills]})
        if text is None:
            return
        try:
            parsed = P.parse_merge(text, [s.skill_id for s in skills])
        except P.ParseError as exc:
            lib.note_rejections("merge", [f"merge answer unusable: {exc}"], gen)
            return
        lib.apply_merge(parsed, gen)

    # ----- reporting and state ------------------------------------------------------------
    def population(self) -> list[dict[str, Any]]:
        return [dict(r) for r in self.elites()]

    def state_dict(self) -> dict[str, Any]:
        cfg = asdict(self.config)
        for key, default in STATE_DEFAULTS.items():  # a run without them stores the state it always had
            if key in cfg and cfg[key] == default and type(cfg[key]) is type(default):
                cfg.pop(key)
        state = {
            "name": self.name, "config": cfg, "budget": self.budget, "evaluations": self.evaluations,
            "generation": self.generation, "rng": rng_state(self.rng), "task": self.task,
            "archive": self.archive, "seen": sorted(self.seen), "history": self.history,
            "library": self.library.state_dict(), "degraded": self.degraded, "llm_calls": dict(self.llm_calls),
            "transfer": asdict(self.transfer) if self.transfer else None,
        }
        if self.prompts_shortened:
            state["prompts_shortened"] = {op: dict(v) for op, v in self.prompts_shortened.items()}
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("name") != self.name:
            raise ValueError(f"state is for searcher {state.get('name')!r}, not {self.name!r}")
        policy = self.config.on_llm_failure  # this session's policy wins over the one saved with the state
        self.config = AgentConfig(**state["config"])
        self.config.on_llm_failure = policy
        self.budget = int(state["budget"])
        self.evaluations = int(state["evaluations"])
        self.generation = int(state["generation"])
        self.rng = restore_rng(state["rng"])
        self.task = state["task"]
        self.archive = {k: dict(v) for k, v in state["archive"].items()}
        self.seen = set(state["seen"])
        self.history = {k: list(v) for k, v in state["history"].items()}
        self.library = SkillLibrary()
        self.library.load_state_dict(state["library"])
        self._library_switches()
        self.degraded = bool(state.get("degraded", False)) and self.config.on_llm_failure != "stop"
        self.llm_calls = dict(state.get("llm_calls", {}))
        self.prompts_shortened = {op: dict(v) for op, v in (state.get("prompts_shortened") or {}).items()}
        t = state.get("transfer")
        self.transfer = Transfer(**t) if t else None


def _clipped(texts: list[str], limit: int = 500) -> list[str]:
    """Notes and reasons for a candidate's meta, each clipped: they may quote an LLM answer, and the meta
    is stored twice (batch, evaluation) per candidate."""
    from autorobotist.llm.sanitize import clip

    return [clip(str(t), limit) for t in texts]
