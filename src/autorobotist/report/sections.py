"""What each section of the report shows, as plain data for its template (``report/templates``).

One function per section, in page order; each returns a dict of strings, numbers, thumbnails
(:class:`~autorobotist.report.images.Thumb`) and lists of those, or None when the section has nothing
to show.  No markup is built here: every string, including LLM-written text, is escaped by the
template engine when the page is rendered (:mod:`autorobotist.report.html`).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
from collections.abc import Iterable
from typing import Any

from autorobotist.llm.offline import OFFLINE_LABEL
from autorobotist.report.data import RunData
from autorobotist.report.fallback import FLAG_SHARE
from autorobotist.report.images import ReportImages
from autorobotist.report.metrics import Comparison, compare, compare_seeds, summarise
from autorobotist.run.summary import NOT_CONFIRMED, RunSummary
from autorobotist.skills.library import Observation, Skill, SkillLibrary
from autorobotist.store.run import EvalRecord

OFFLINE_BANNER = f"{OFFLINE_LABEL} was used"


def _profile(r: RunData) -> str:
    """The agent profile a run ran (a configuration without one ran as ``auto+``)."""
    options = r.config.get("options") or {}
    return str(options.get("profile") or "auto+")
ELITES_SHOWN = 8
EVIDENCE_SHOWN = 12
"""Supporting observations drawn per rule (most recent first); the rest are counted."""
TIMELINE_EVENTS = ("add", "merge", "import", "new_leaf", "leaf_description_update", "reattribution",
                   "contradiction_resolved", "rule_contested", "rule_uncontested", "import_contradictions")
"""Library audit events shown in the timeline (the others are only counted)."""


def num(x: Any, digits: int = 3) -> str:
    """``x`` with ``digits`` decimals; "n/a" for None / NaN, ±∞ spelled out, non-numbers as text."""
    if x is None:
        return "n/a"
    try:
        f = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(f):
        return "n/a" if math.isnan(f) else ("−∞" if f < 0 else "∞")
    return f"{f:.{digits}f}"


def signed(x: float | None, digits: int = 3) -> str:
    """``x`` with an explicit sign, "n/a" when missing or not finite."""
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x:+.{digits}f}"


def _summary(r: RunData) -> RunSummary:
    """The run's summary (:func:`~autorobotist.report.data.load_run` always sets it)."""
    assert r.summary is not None, f"{r.path}: RunData without its summary (read runs with load_run)"
    return r.summary


def confirmed_text(s: RunSummary) -> str:
    """The runs table's confirmed-fitness cell: the best body's mean and range over its fresh seeds, and the
    best confirmed body when it is another one; ``not confirmed`` without confirmations."""
    c = s.confirmed
    best = c.best if c is not None else None
    if c is None or best is None:
        return NOT_CONFIRMED
    text = f"{num(best.mean)} [{num(best.low)}, {num(best.high)}] over {len(best.fitness)} fresh seeds"
    top = c.best_confirmed
    if top is not None and top.body_hash != best.body_hash:
        text += f"; best confirmed: rank {top.rank} ({top.body_hash[:8]}) {num(top.mean)}"
    return text


def _banner(cls: str, text: str, strong: str | None = None, **attrs: str) -> dict[str, Any]:
    return {"cls": cls, "strong": strong, "text": text, "id": attrs.get("id"),
            "data_fallback": attrs.get("data_fallback")}


# ----- header and runs table ----------------------------------------------------------------
def header(runs: list[RunData], baselines: set[int], started: float,
           fallback_flag: float | None = None) -> dict[str, Any]:
    """The page header (``sub``, ``meta``), the banners that open the main column, the runs table."""
    from autorobotist import __version__

    def uniq(values: Iterable[Any]) -> str:
        return ", ".join(str(v) for v in sorted(set(values), key=str))

    sub = (f"{uniq(r.task for r in runs)} · {uniq(f'{r.size}×{r.size}' for r in runs)} · "
           f"protocol {uniq(r.protocol for r in runs)} · seeds {uniq(r.seed for r in runs)}")
    stamp = _dt.datetime.fromtimestamp(started).strftime("%Y-%m-%d %H:%M")
    banners: list[dict[str, Any]] = []
    offline = [r.label for r in runs if r.offline]
    if offline:
        banners.append(_banner("banner offline", f": run(s) {', '.join(offline)} used the offline heuristic backend; "
                               "their proposals and library decisions come from hand-written rules, not a language "
                               "model.", OFFLINE_BANNER, id="offline-banner"))
    if any(r.protocol == "debug" for r in runs):
        banners.append(_banner("banner debug", ": fitness is an instant pseudo-fitness from voxel counts, not how "
                               "well a robot performs.", "debug protocol"))
    if any(r.protocol == "open-loop" for r in runs):
        banners.append(_banner("banner note", ": fitness is the return of the best periodic gait found without "
                               "learning, not a PPO-trained controller's (the paper's `paper` protocol); compare it "
                               "only with other open-loop numbers.", "open-loop protocol"))
    unfinished = [f"{r.label} ({r.status})" for r in runs if r.status != "finished"]
    if unfinished:
        banners.append(_banner("banner note", "Not finished: " + ", ".join(unfinished)))
    flag = FLAG_SHARE if fallback_flag is None else fallback_flag
    summaries = [_summary(r).with_flag(flag) for r in runs]
    shares = {i: s.fallback for i, s in enumerate(summaries) if s.fallback is not None}
    for i, fb in shares.items():
        if fb.fallback or fb.upkeep_failed:
            per = ", ".join(f"g{g.generation} {g.fallback}/{g.path_a}" for g in fb.generations if g.fallback)
            banners.append(_banner("banner offline" if fb.flagged else "banner note",
                                   f": {runs[i].label}: {fb.line()}. Per generation (fell back / Path A slots): "
                                   f"{per or 'none'}.", "mostly GA" if fb.mostly_ga else
                                   "fallback above threshold" if fb.flagged else "GA fallback",
                                   data_fallback=runs[i].label))
    sets = []
    for r in runs:
        raw = r.meta.get("prompt_templates")
        if raw:
            pt = json.loads(raw)
            digest = hashlib.sha256(json.dumps(pt.get("sha256", {}), sort_keys=True).encode()).hexdigest()[:12]
            own = f" (own: {', '.join(pt.get('overridden') or [])})" if pt.get("overridden") else ""
            sets.append(f"{r.label}: {pt.get('source')}{own}, set sha256 {digest}")
    if sets:
        banners.append(_banner("banner note", ": " + "; ".join(sets), "prompt templates", id="prompt-templates"))
    rows = []
    for i, r in enumerate(runs):
        summary = summaries[i]
        failed = summary.failed
        fb = shares.get(i)
        ga = "—" if fb is None or fb.share is None else (
            f"{100 * fb.share:.0f}% ({fb.fallback}/{fb.path_a})" + (
                " ⚠ mostly GA" if fb.mostly_ga else " ⚠ fallback" if fb.flagged else ""))
        if fb is not None and fb.upkeep_failed:
            ga += f"; upkeep {fb.upkeep_failed}/{fb.upkeep_calls} failed"
        if fb is not None and fb.library_never_formed:
            ga += " ⚠ library never formed"
        used = summary.tokens
        if used is not None and used.calls and r.meta.get("llm_is_language_model") == "1":
            ga += f"; {used.tokens_in:,} + {used.tokens_out:,} LLM tokens"
        rows.append({"label": r.label, "baseline": i in baselines, "cells": [
            r.method, r.task, f"{r.size}×{r.size}", r.protocol, r.seed, r.config.get("budget", "?"),
            f"{len(r.evals)}" + (f" ({failed} failed)" if failed else ""), len(r.generations), r.status,
            (r.meta.get("llm_label") or ("—" if r.method != "auto" else "?"))
            + (f"; profile {_profile(r)}" if r.method == "auto" else ""), ga,
            num(summary.best_fitness), confirmed_text(summary)]})
    return {"sub": sub, "meta": f"{len(runs)} run(s) · written {stamp} by autorobotist {__version__}",
            "banners": banners, "rows": rows}


# ----- curves, comparison, generations, elites ----------------------------------------------
def curves(runs: list[RunData], baselines: set[int], images: ReportImages) -> dict[str, Any]:
    """One best-fitness-so-far figure per (task, size): ``figs`` of ``{src, alt}``."""
    groups: dict[tuple[str, int], list[int]] = {}
    for i, r in enumerate(runs):
        if r.evals:
            groups.setdefault((r.task, r.size), []).append(i)
    figs = [{"src": images.curves(runs, idx, baselines, k), "alt": f"best fitness so far, {task} {size}x{size}"}
            for k, ((task, size), idx) in enumerate(sorted(groups.items()))]
    return {"figs": figs}


def _pick_baseline(r: RunData, runs: list[RunData], baselines: set[int]) -> int | None:
    cands = [j for j in baselines if runs[j] is not r and runs[j].evals]
    same = [j for j in cands if (runs[j].task, runs[j].size) == (r.task, r.size)]
    for key in (lambda j: (runs[j].protocol, runs[j].seed) == (r.protocol, r.seed),
                lambda j: runs[j].protocol == r.protocol, lambda j: True):
        hit = [j for j in same if key(j)]
        if hit:
            return hit[0]
    return None


def _confirmed_mean(r: RunData) -> float | None:
    """The run's reported best body's mean fitness over its fresh seeds (None: not confirmed)."""
    c = _summary(r).confirmed
    best = c.best if c is not None else None
    return best.mean if best is not None else None


def _or_not_confirmed(x: float | None) -> str:
    return NOT_CONFIRMED if x is None else num(x)


def comparison(runs: list[RunData], baselines: set[int]) -> dict[str, Any]:
    """Each run against its baseline (``rows``), mean and 95 % CI over seeds per method (``seed_rows``)."""
    if not baselines:
        return {"baselines": False, "rows": [], "seed_rows": [], "notes": []}
    rows: list[list[Any]] = []
    seed_rows: list[dict[str, Any]] = []
    groups: dict[tuple[str, str, int, str, str], list[tuple[list[float | None], list[float | None]]]] = {}
    confirmed: dict[tuple[str, str, int, str, str], list[tuple[float | None, float | None]]] = {}
    notes: list[str] = []
    for i, r in enumerate(runs):
        if i in baselines or not r.evals:
            continue
        j = _pick_baseline(r, runs, baselines)
        if j is None:
            notes.append(f"{r.label}: no baseline run with the same task and size.")
            continue
        g = runs[j]
        c: Comparison = compare(r.fitness, g.fitness, mode="truncate")
        ca, cg = _confirmed_mean(r), _confirmed_mean(g)
        rows.append([r.label, g.label, c.budget, num(c.max_fitness_a), num(c.max_fitness_b), signed(c.delta),
                     num(c.S, 2), num(c.L, 2), _or_not_confirmed(ca), _or_not_confirmed(cg), "; ".join(c.notes)])
        key = (r.method, g.method, r.size, r.task, r.protocol)
        groups.setdefault(key, []).append((r.fitness, g.fitness))
        confirmed.setdefault(key, []).append((ca, cg))
    for (ma, mg, size, task, _proto), pairs in sorted(groups.items()):
        if len(pairs) < 2:
            continue
        s = compare_seeds(pairs, mode="truncate")

        def ci(key: str, digits: int = 3, s: dict = s) -> str:
            m = s[key]
            return f"{num(m.mean, digits)} [{num(m.ci_low, digits)}, {num(m.ci_high, digits)}]"

        def ci_confirmed(side: int, key: tuple = (ma, mg, size, task, _proto)) -> str:
            values = [v[side] for v in confirmed[key] if v[side] is not None]
            if not values:
                return NOT_CONFIRMED
            m = summarise(values)
            return f"{num(m.mean)} [{num(m.ci_low)}, {num(m.ci_high)}] ({len(values)} seeds)"

        seed_rows.append({"title": f"{ma}: mean [95% CI] over {len(pairs)} seeds", "cells": [
            mg, f"{task} {size}×{size}", ci("max_fitness_a"), ci("max_fitness_b"), ci("delta"), ci("S", 2),
            ci("L", 2), ci_confirmed(0), ci_confirmed(1), "; ".join(n for k in ("S", "delta") for n in s[k].notes)]})
    return {"baselines": True, "rows": rows, "seed_rows": seed_rows, "notes": notes}


def generations(runs: list[RunData]) -> dict[str, Any] | None:
    """Per run with generations: ``{label, n, rows}``, rows of the per-generation statistics."""
    blocks = []
    for r in runs:
        if not r.generations:
            continue
        rows = []
        for g in r.generations:
            s = g.get("stats", {})
            origins = s.get("origins", {})
            rows.append([g["generation"], s.get("n", ""), s.get("failed", ""), num(s.get("max")), num(s.get("mean")),
                         num(s.get("median")), num(g.get("best_fitness")),
                         " · ".join(f"{k} {v}" for k, v in sorted(origins.items())) if origins else ""])
        blocks.append({"label": r.label, "n": len(r.generations), "rows": rows})
    return {"blocks": blocks} if blocks else None


def origin_text(rec: EvalRecord) -> str:
    """Where an evaluated body came from, in words."""
    m = rec.meta
    if rec.origin == "llm":
        skill = m.get("skill") or "no skill"
        leaf = f" / {m['intended_leaf']}" if m.get("intended_leaf") else ""
        return f"LLM edit ({skill}{leaf})"
    return {"mutation": "GA mutation", "fallback": "GA mutation (LLM slot fallback)", "llm_init": "LLM cold start",
            "init": "random initial body"}.get(rec.origin, rec.origin)


def elites(runs: list[RunData], images: ReportImages) -> dict[str, Any] | None:
    """The best :data:`ELITES_SHOWN` bodies of each run as cards."""
    blocks = []
    for r in runs:
        ranked = r.ranked()[:ELITES_SHOWN]
        if not ranked:
            continue
        c = _summary(r).confirmed
        confirmed = {b.body_hash: b for b in c.bodies} if c is not None else {}

        def confirmed_card(h: str, c: Any = c, confirmed: dict = confirmed) -> str | None:
            b = confirmed.get(h)
            return (f"{c.label()}: {num(b.mean)} [{num(b.low)}, {num(b.high)}]" if b is not None else None)

        cards = [{"k": k, "thumb": images.body(rec.body, 84), "fitness": num(rec.fitness),
                  "where": f"eval {rec.eval_index} · gen {rec.generation}", "origin": origin_text(rec),
                  "confirmed": confirmed_card(rec.body_hash)}
                 for k, rec in enumerate(ranked, 1)]
        blocks.append({"label": r.label, "cards": cards})
    return {"blocks": blocks} if blocks else None


# ----- design trace ---------------------------------------------------------------------------
def _leaf_claim(r: RunData, gen: int, skill_id: str | None, leaf_id: str | None) -> tuple[str | None, str | None]:
    """(claim, description) of ``leaf_id`` in the library as it was when generation ``gen`` was proposed."""
    if not skill_id or not leaf_id:
        return None, None
    for lib in (r.snapshots.get(gen - 1), r.library):
        if lib is None or skill_id not in lib.skills:
            continue
        leaf = lib.skills[skill_id].leaf(leaf_id)
        if leaf is not None:
            return leaf.claim, leaf.description
    return None, None


def trace_steps(r: RunData) -> list[tuple[int, EvalRecord]]:
    """(generation, best-so-far record after it) at every generation where the best changed."""
    by_gen: dict[int, list[EvalRecord]] = {}
    for e in r.evals:
        by_gen.setdefault(e.generation, []).append(e)
    out: list[tuple[int, EvalRecord]] = []
    best: EvalRecord | None = None
    for g in sorted(by_gen):
        for e in by_gen[g]:
            if e.fitness is not None and (best is None or e.fitness > (best.fitness or -math.inf)):
                best = e
        if best is not None and (not out or out[-1][1] is not best):
            out.append((g, best))
    return out


def trace(runs: list[RunData], images: ReportImages) -> dict[str, Any] | None:
    """Per Auto-Robotist run: the trace plot and one card per change of the best body."""
    blocks = []
    for i, r in enumerate(runs):
        if r.method != "auto" or not r.evals:
            continue
        steps = trace_steps(r)
        hashes = {e.body_hash: e for e in r.evals}
        cards = []
        for k, (g, rec) in enumerate(steps, 1):
            m = rec.meta
            card: dict[str, Any] = {"k": k, "gen": g, "fitness": num(rec.fitness), "origin": origin_text(rec),
                                    "thumb": images.body(rec.body, 84), "rule": None, "why": None, "parent": None}
            if rec.origin == "llm":
                claim, desc = _leaf_claim(r, rec.generation, m.get("skill"), m.get("intended_leaf"))
                if claim:
                    card["rule"] = {"leaf": m.get("intended_leaf"), "claim": claim, "description": desc or ""}
                if m.get("reasoning"):
                    text = str(m["reasoning"])
                    card["why"] = text[:240] + ("…" if len(text) > 240 else "")
            elif rec.origin == "fallback" and m.get("fallback"):
                card["why"] = f"fallback: {m['fallback']}"[:200]
            parent = hashes.get(rec.parent or "")
            if parent is not None and parent.fitness is not None and rec.fitness is not None:
                card["parent"] = {"thumb": images.body(parent.body, 30),
                                  "gain": f" gain {signed(rec.fitness - parent.fitness)}"}
            cards.append(card)
        blocks.append({"label": r.label, "plot": images.trace(r, steps, str(i)), "cards": cards})
    return {"blocks": blocks} if blocks else None


# ----- skill library --------------------------------------------------------------------------
def _skill_card(r: RunData, s: Skill, share: float | None, obs: dict[int, Observation], images: ReportImages,
                run_key: str) -> dict[str, Any]:
    weight = f"weight {s.weight(r.library.delta_max if r.library else 2.0):.3f}"
    if share is not None:
        weight += f" · sampling share {share:.0%}"
    facts = [f"structure: {s.l1.structure}", f"tasks: {', '.join(s.task_family)}", f"created gen {s.created_gen}",
             f"{len(s.observations)} L3 observations"]
    if s.merged_from:
        facts.append(f"merged from {', '.join(s.merged_from)}")
    clash = {lf.leaf_id: [o.leaf_id for o in g if o is not lf] for g in s.contradictions() for lf in g}
    rules = []
    for leaf in s.leaves:
        shown = list(reversed(leaf.obs_ids))[:EVIDENCE_SHOWN]
        evidence = []
        for oid in shown:
            o = obs.get(oid)
            if o is None:
                continue
            gain = o.gain
            evidence.append({"thumb": images.body(o.child_body, 40), "oid": oid, "gain": signed(gain, 2),
                             "cls": "gain pos" if gain is not None and gain > 0 else
                             ("gain neg" if gain is not None and gain < 0 else "gain"),
                             "title": f"observation {oid}, fitness {num(o.fitness)}, generation {o.generation}"})
        rules.append({"positive": leaf.polarity == "positive", "polarity": leaf.polarity, "leaf_id": leaf.leaf_id,
                      "claim": leaf.claim, "description": leaf.description,
                      "clash": ", ".join(clash[leaf.leaf_id]) if leaf.leaf_id in clash else None,
                      "contested": leaf.contested,
                      "avg_gain": signed(leaf.avg_gain), "support": leaf.support, "evidence": evidence,
                      "more": len(leaf.obs_ids) - len(shown)})
    free = [o for o in s.observations if o.leaf_id is None]
    return {"id": f"skill-{run_key}-{s.skill_id}", "skill_id": s.skill_id, "imported": s.imported,
            "source": json.dumps(s.source or {}, sort_keys=True), "weight": weight, "facts": " · ".join(facts),
            "structure": s.l1.structure, "condition": s.l1.condition, "rules": rules,
            "free": f"{len(free)} rule-free observation(s) ({sum(1 for o in free if o.exhausted)} exhausted)."
            if free else None}


def _audit_row(ev: dict[str, Any]) -> dict[str, Any]:
    """One timeline row as the template's ``kind`` branch reads it (every field present, as text)."""
    kind = ev.get("event")
    leaf = ev.get("leaf") or {}
    l1 = ev.get("l1") or {}
    row = {"kind": kind, "gen": ev.get("gen"), "skill_id": ev.get("skill_id") or "",
           "survivor": ev.get("survivor") or "", "leaf_id": ev.get("leaf_id") or "", "text": ""}
    if kind == "add":
        row["text"] = f" ({l1.get('structure', '')}): {l1.get('condition', '')}"
    elif kind == "merge":
        row["absorbed"] = ", ".join(ev.get("absorbed", []))
        row["text"] = f" — {ev.get('group_label', '')}: {ev.get('reason', '')}"
    elif kind == "import":
        row["text"] = ", ".join(ev.get("skill_ids", [])) or "none"
    elif kind == "new_leaf":
        row.update(leaf_id=leaf.get("leaf_id") or "", polarity=leaf.get("polarity", ""), claim=leaf.get("claim", ""),
                   text=f": {leaf.get('description', '')}")
    elif kind == "leaf_description_update":
        row["text"] = f" ({ev.get('mode', '')}): {ev.get('new', '')}"
    elif kind == "contradiction_resolved":
        row.update(claim=ev.get("claim", ""), folded=", ".join(sorted(ev.get("leaf_id_map", {}))),
                   text=f" ({ev.get('polarity', '')}, ḡ {signed(ev.get('avg_gain'))}, support {ev.get('support')})")
    elif kind in ("rule_contested", "rule_uncontested"):
        row["text"] = (f"{ev.get('skill_id', '')} / {ev.get('leaf_id', '')} {ev.get('claim', '')} "
                       f"({ev.get('polarity', '')}, ḡ {signed(ev.get('avg_gain'))}, support {ev.get('support')}): "
                       f"{ev.get('reason', '')}")
    elif kind == "import_contradictions":
        row["text"] = "; ".join(
            f"{c.get('claim')}: " + ", ".join(f"{r.get('skill_id')}/{r.get('leaf_id')} {r.get('polarity')}"
                                              for r in c.get("rules", []))
            for c in ev.get("contradictions", [])) + " — archetype-dependent, not a general rule"
    elif kind == "reattribution":
        row["text"] = (f"{len(ev.get('moved', {}))} pool observation(s) moved; {ev.get('left_in_pool', '?')} left in "
                       "the pool")
    return row


def _audit(lib: SkillLibrary) -> dict[str, Any]:
    counts: dict[str, int] = {}
    for ev in lib.audit:
        counts[ev.get("event", "?")] = counts.get(ev.get("event", "?"), 0) + 1
    return {"rows": [_audit_row(ev) for ev in lib.audit if ev.get("event") in TIMELINE_EVENTS],
            "summary": "Audit events: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())),
            "rejected": [[ev.get("gen"), ev.get("op", ""), ev.get("reason", "")] for ev in lib.audit
                         if ev.get("event") == "rejected"]}


def library(runs: list[RunData], images: ReportImages) -> dict[str, Any] | None:
    """Per run with a library: its facts, weights plot, skill cards (by sampling share) and audit timeline."""
    blocks = []
    for i, r in enumerate(runs):
        if r.library_error:
            blocks.append({"label": r.label, "error": r.library_error})
            continue
        lib = r.library
        if lib is None:
            continue
        skills = lib.retrieve(r.task)
        shares = dict(zip([s.skill_id for s in skills], lib.weights(skills), strict=True))
        n_pos = sum(len(s.positive) for s in lib.skills.values())
        n_neg = sum(len(s.negative) for s in lib.skills.values())
        n_obs = sum(len(s.observations) for s in lib.skills.values())
        facts = (f"{len(lib.skills)} skill(s) · {n_pos} positive and {n_neg} negative L2 rule(s) · {n_obs} L3 "
                 f"observation(s) in skills · {len(lib.unassigned)} in the unassigned pool · "
                 f"{sum(1 for s in lib.skills.values() if s.imported)} imported")
        obs = {o.obs_id: o for _, o in lib.observations()}
        key = str(i)
        cards = [_skill_card(r, s, shares.get(s.skill_id), obs, images, key) for s in
                 sorted(lib.skills.values(), key=lambda s: (-shares.get(s.skill_id, 0.0), s.skill_id))]
        blocks.append({"label": r.label, "error": None, "facts": facts,
                       "weights": images.weights(r, key) if r.snapshots else None, "skills": cards,
                       "audit": _audit(lib)})
    return {"blocks": blocks} if blocks else None


# ----- LLM audit ------------------------------------------------------------------------------
def llm(runs: list[RunData]) -> dict[str, Any] | None:
    """Per run with LLM records: calls, tokens, latency and cost per operation, and every request.

    Each block has ``k`` (the run's index), ``chars`` (characters of prompts and responses) and
    ``requests`` (``{summary, error, prompt, text, error_text}``); the page decides where they go.
    """
    blocks = []
    for k, r in enumerate(runs):
        if not r.llm:
            continue
        ops: dict[str, dict[str, float]] = {}
        for rec in r.llm:
            o = ops.setdefault(str(rec.get("operation", "?")), {"n": 0, "err": 0, "tin": 0, "tout": 0, "lat": 0.0,
                                                                 "cost": 0.0})
            o["n"] += 1
            o["err"] += 1 if rec.get("error") else 0
            o["tin"] += int(rec.get("tokens_in") or 0)
            o["tout"] += int(rec.get("tokens_out") or 0)
            o["lat"] += float(rec.get("latency_s") or 0.0)
            o["cost"] += float(rec.get("cost_usd") or 0.0)

        def cells(o: dict[str, float]) -> list[Any]:
            return [int(o["n"]), int(o["err"]), int(o["tin"]), int(o["tout"]), num(o["lat"] / max(o["n"], 1), 2),
                    num(o["lat"], 1), num(o["cost"], 4)]

        total = {key: sum(o[key] for o in ops.values()) for key in ("n", "err", "tin", "tout", "lat", "cost")}
        items = []
        chars = 0
        for rec in r.llm:
            err = rec.get("error")
            prompt, text = str(rec.get("prompt") or ""), rec.get("text")
            chars += len(prompt) + len(str(text or ""))
            items.append({"summary": f"#{rec.get('seq', '?')} · gen {rec.get('_generation', '?')} · "
                                     f"{rec.get('operation', '?')} · {rec.get('model', '')} · "
                                     f"{rec.get('tokens_in', 0)}→{rec.get('tokens_out', 0)} tokens · "
                                     f"{num(rec.get('latency_s'), 2)} s",
                          "error": bool(err), "prompt": prompt, "text": text if text is not None else "(no text)",
                          "error_text": f"{rec.get('error_kind') or ''} {err}".strip() if err else None})
        blocks.append({"k": k, "label": r.label, "backend": r.meta.get("llm_label") or r.llm[0].get("backend", ""),
                       "rows": [[op, *cells(o)] for op, o in sorted(ops.items())], "total": cells(total),
                       "requests": items, "chars": chars,
                       "what": f"all {len(r.llm)} requests with prompts and responses"})
    return {"blocks": blocks} if blocks else None


# ----- rollouts -------------------------------------------------------------------------------
def rollouts(runs: list[RunData], images: ReportImages, steps: int | None, progress: bool) -> dict[str, Any] | None:
    """A GIF of each run's best body; a failed simulation becomes a note on its card, not a failed report."""
    from autorobotist.report.rollout import rollout_run

    cards = []
    for i, r in enumerate(runs):
        if not r.ranked():
            continue
        path, rel = images.path(f"rollout_{i}.gif")
        try:
            res, rec = rollout_run(r, 1, path, steps=steps, progress=progress)
        except Exception as exc:  # a broken simulation must not cost the whole report
            cards.append({"label": r.label, "failed": f"rollout failed: {type(exc).__name__}: {exc}"})
            continue
        ctrl = res.controller
        cards.append({"label": r.label, "failed": None, "src": rel, "controller": ctrl.label, "exact": ctrl.exact,
                      "honesty": "the controller that produced the fitness" if ctrl.exact else
                      "NOT the controller behind the run's fitness (that one is not stored)",
                      "what": f"best body (fitness {num(rec.fitness)}, eval {rec.eval_index}); episode return "
                              f"{num(res.episode_return)} over {res.steps} steps", "notes": list(res.notes)})
    return {"cards": cards} if cards else None
